"""The episode logger and reader: every topic round-trips, crashes leave readable files."""

from __future__ import annotations

import json
import shutil
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest

import hsim  # noqa: F401  (sets MUJOCO_GL before mujoco is imported)
from hsim.errors import InvalidConfig, McapReadError, TruncatedMcap
from hsim.failures import Failure, FailureKind, Outcome
from hsim.log.messages import DecisionMessage, EventKind, EventMessage
from hsim.log.reader import iter_records, read_episode
from hsim.log.images import ImageEncoding, draw_overlay
from hsim.log.writer import EpisodeLogger, LogRates, camera_topic, quat_wxyz_from_matrix

JOINTS = [f"robot0_joint{i}" for i in range(1, 8)]
BODIES = ["SquareNut_main", "RoundNut_main"]


@dataclass
class Truth:
    """What a synthetic episode logged, to compare the reader against."""

    path: Path
    camera: str
    K: np.ndarray
    T_world_cam: np.ndarray
    rgb: dict[float, np.ndarray] = field(default_factory=dict)
    depth_m: dict[float, np.ndarray] = field(default_factory=dict)
    overlay: dict[float, np.ndarray] = field(default_factory=dict)
    poses: dict[float, dict[str, tuple[np.ndarray, np.ndarray]]] = field(default_factory=dict)
    joints: dict[float, tuple[np.ndarray, np.ndarray, np.ndarray]] = field(default_factory=dict)
    decisions: list[tuple[float, DecisionMessage]] = field(default_factory=list)
    events: list[tuple[float, EventMessage]] = field(default_factory=list)
    outcome: Outcome | None = None
    logger: EpisodeLogger | None = None


@pytest.fixture(scope="session")
def rendered(nut_scene):
    """One real 128x128 RGB-D frame of the nut scene and its camera model."""
    import mujoco

    from hsim.world.render import CameraRenderer

    data = mujoco.MjData(nut_scene.model)
    nut_scene.reset(data, 0)
    cam = nut_scene.camera_model(data, width_px=128, height_px=128)
    with CameraRenderer(nut_scene.model, cam.name, 128, 128) as r:
        rgb, depth = r.rgb(data), r.depth_m(data)
    return rgb, depth, cam


def write_synthetic_episode(out_dir: Path, seed: int, rendered, *, sim_s: float = 2.0, dt_s: float = 0.002,
                            image_format: str = "png", success: bool = True, close: bool = True) -> Truth:
    """A fake episode at a 2 ms control step: states at 50 Hz, images at 4 Hz, two decisions.

    Frames are the real rendered frame, shifted a little per time so they differ.
    """
    rgb0, depth0, cam = rendered
    rng = np.random.default_rng(seed)
    log = EpisodeLogger(out_dir, seed, scene="scenes/nut_assembly.xml", perception="oracle",
                        encoding=ImageEncoding(image_format))
    truth = Truth(log.path, cam.name, cam.K, cam.T_world_cam)
    log.log_calibration(0.0, cam.name, cam.K, cam.width_px, cam.height_px, cam.T_world_cam)
    decision_times = {0.0: "pick_square", 1.0: "place_square"}
    n = int(round(sim_s / dt_s))
    for i in range(n + 1):
        t = i * dt_s
        if log.due_state(t):
            poses = {}
            for b in [*BODIES, "ee", "target"]:
                q = rng.normal(size=4)
                poses[b] = (rng.uniform(-1, 1, 3), q / np.linalg.norm(q))
            q, qd, tau = rng.normal(size=7), rng.normal(size=7), rng.normal(size=7)
            log.log_transforms(t, poses)
            log.log_joint_states(t, JOINTS, q, qd, tau)
            truth.poses[t], truth.joints[t] = poses, (q, qd, tau)
        decision = next((s for td, s in decision_times.items() if abs(td - t) < 1e-9), None)
        if log.due_image(t) or decision is not None:
            rgb = np.roll(rgb0, i, axis=1)
            log.log_image(t, cam.name, rgb)
            truth.rgb[t] = rgb
        if decision is not None:
            depth = depth0 + np.float32(t)
            log.log_depth(t, cam.name, depth)
            truth.depth_m[t] = depth
            uv = rng.uniform(0, 127, (2, 2))
            ov = draw_overlay(truth.rgb[t], uv, ["handle", "peg"])
            log.log_overlay(t, cam.name, ov)
            truth.overlay[t] = ov
            d = DecisionMessage(sub_task=decision, sub_task_index=len(truth.decisions), camera=cam.name,
                                labels=["handle", "peg"], pixels_uv=uv.tolist(),
                                all_pixels_uv={"handle": uv[0].tolist(), "peg": uv[1].tolist()}, confidence=0.75,
                                class_probs=None,
                                target_world_m={"handle": rng.normal(size=3).tolist(), "peg": [None, None, None]})
            log.log_decision(t, d)
            truth.decisions.append((t, d))
            ev = EventMessage(kind=EventKind.PRIMITIVE_START, primitive=decision.split("_")[0])
            log.log_event(t, ev)
            truth.events.append((t, ev))
            ev = EventMessage(kind=EventKind.PRIMITIVE_END, primitive=decision.split("_")[0], success=True)
            log.log_event(t + 0.5, ev)
            truth.events.append((t + 0.5, ev))
    truth.outcome = Outcome(success, None if success else Failure(FailureKind.NOT_ON_TARGET, "nut not on peg"))
    if close:
        log.close(truth.outcome)
    else:
        log.flush()
        truth.logger = log
    return truth


@pytest.fixture(scope="module")
def episode(tmp_path_factory, rendered) -> Truth:
    return write_synthetic_episode(tmp_path_factory.mktemp("run"), 7, rendered)


# -- round trip ----------------------------------------------------------------------


def test_schemas_are_foxglove_well_known(episode):
    log = read_episode(episode.path, decode_images=False)
    cam = episode.camera
    expected = {
        camera_topic(cam, "image"): "foxglove.CompressedImage",
        camera_topic(cam, "overlay"): "foxglove.CompressedImage",
        camera_topic(cam, "depth"): "foxglove.RawImage",
        camera_topic(cam, "calibration"): "foxglove.CameraCalibration",
        camera_topic(cam, "keypoints"): "foxglove.ImageAnnotations",
        "/tf": "foxglove.FrameTransforms",
        "/joint_states": "foxglove.JointStates",
        "/hsim/decision": "hsim.Decision",
        "/hsim/event": "hsim.Event",
        "/hsim/episode": "hsim.Episode",
    }
    assert {t: s.schema for t, s in log.topics.items()} == expected


def test_every_protobuf_topic_decodes_with_plain_mcap(episode):
    """An outside tool with mcap + mcap-protobuf-support (and json) reads every message."""
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory

    counts: dict[str, int] = {}
    with open(episode.path, "rb") as f:
        reader = make_reader(f)
        factory = DecoderFactory()
        for schema, channel, message in reader.iter_messages():
            if channel.message_encoding == "protobuf":
                factory.decoder_for("protobuf", schema)(message.data)
            else:
                assert schema.encoding == "jsonschema"
                json.loads(schema.data)
                json.loads(message.data)
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
    assert counts["/tf"] == len(episode.poses) + 1  # + the camera's pose with the calibration


def test_decision_keypoints_as_foxglove_image_annotations(episode):
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory

    with open(episode.path, "rb") as f:
        msgs = list(make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages(
            topics=[camera_topic(episode.camera, "keypoints")]))
    assert len(msgs) == len(episode.decisions)
    for (_s, _c, m, ann), (t, d) in zip(msgs, episode.decisions):
        assert m.log_time == round(t * 1e9)
        got = [(c.position.x, c.position.y) for c in ann.circles]
        np.testing.assert_allclose(got, np.asarray(d.pixels_uv) + 0.5)  # Foxglove: origin at a pixel corner
        assert [x.text for x in ann.texts] == d.labels


def test_transforms_and_joint_states_round_trip_exactly(episode):
    log = read_episode(episode.path, topics=["/tf", "/joint_states"])
    body_tfs = [r for r in log.transforms if "ee" in r.poses]
    assert [r.t_s for r in body_tfs] == pytest.approx(sorted(episode.poses))
    for rec in body_tfs:
        want = episode.poses[min(episode.poses, key=lambda t: abs(t - rec.t_s))]
        assert set(rec.poses) == set(want)
        for name, (pos, quat) in want.items():
            np.testing.assert_allclose(rec.poses[name].pos_m, pos, atol=1e-9, rtol=0)
            np.testing.assert_allclose(rec.poses[name].quat_wxyz, quat, atol=1e-9, rtol=0)
    last_t = max(episode.poses)
    for name, (pos, _q) in episode.poses[last_t].items():
        np.testing.assert_allclose(log.final_poses()[name].pos_m, pos, atol=1e-9, rtol=0)
    assert len(log.joint_states) == len(episode.joints)
    for rec in log.joint_states:
        q, qd, tau = episode.joints[min(episode.joints, key=lambda t: abs(t - rec.t_s))]
        assert rec.names == JOINTS
        np.testing.assert_array_equal(rec.position, q)
        np.testing.assert_array_equal(rec.velocity, qd)
        np.testing.assert_array_equal(rec.effort, tau)


def test_state_rate_is_50_hz_and_image_rate_4_hz(episode):
    log = read_episode(episode.path, decode_images=False)
    assert log.topics["/joint_states"].rate_hz == pytest.approx(50.0)
    assert log.topics["/joint_states"].count == 101  # 0.00, 0.02, ..., 2.00 s
    assert [r.t_s for r in log.images] == pytest.approx([0.0, 0.25, 0.5, 0.75, 1.0, 1.25, 1.5, 1.75, 2.0])


def test_images_depth_overlay_calibration_round_trip(episode):
    log = read_episode(episode.path)
    assert log.cameras == [episode.camera]
    assert len(log.images) == len(episode.rgb)
    for rec in log.images:
        assert rec.format == "png" and rec.rgb.dtype == np.uint8
        np.testing.assert_array_equal(rec.rgb, episode.rgb[min(episode.rgb, key=lambda t: abs(t - rec.t_s))])
    assert len(log.overlays) == len(episode.overlay) == 2
    for rec in log.overlays:
        np.testing.assert_array_equal(rec.rgb, episode.overlay[min(episode.overlay, key=lambda t: abs(t - rec.t_s))])
    assert len(log.depths) == 2
    for rec in log.depths:
        want = episode.depth_m[min(episode.depth_m, key=lambda t: abs(t - rec.t_s))]
        assert rec.depth_m.dtype == np.float32
        np.testing.assert_array_equal(rec.depth_m, want)
    (cal,) = log.calibrations
    np.testing.assert_array_equal(cal.K, episode.K)
    assert (cal.width, cal.height, cal.camera) == (128, 128, episode.camera)
    np.testing.assert_allclose(cal.T_world_cam, episode.T_world_cam, atol=1e-9, rtol=0)


def test_decisions_events_and_outcome(episode):
    log = read_episode(episode.path, decode_images=False)
    assert [d.message.sub_task for d in log.decisions] == ["pick_square", "place_square"]
    for rec, (t, want) in zip(log.decisions, episode.decisions):
        assert rec.t_s == pytest.approx(t)
        assert rec.message == want  # the same dataclass back, every field
    assert [(e.t_s, e.message) for e in log.events] == [(pytest.approx(t), m) for t, m in sorted(
        episode.events, key=lambda x: x[0])]
    out = log.outcome
    assert out.success is True and out.failure is None and out.failure_kind is None and out.interrupted is False
    assert out.seed == 7 and out.scene == "scenes/nut_assembly.xml" and out.perception == "oracle"
    assert out.checkpoint is None and {"mujoco", "foxglove-sdk", "mcap", "numpy"} <= set(out.versions)
    assert out.sim_s == pytest.approx(2.0)


def test_episode_message_is_last_in_file_and_time_order(episode):
    from mcap.reader import make_reader

    with open(episode.path, "rb") as f:
        topics_file_order = [c.topic for _s, c, _m in make_reader(f).iter_messages(log_time_order=False)]
    with open(episode.path, "rb") as f:
        topics_time_order = [c.topic for _s, c, _m in make_reader(f).iter_messages(log_time_order=True)]
    assert topics_file_order[-1] == "/hsim/episode" == topics_time_order[-1]
    assert topics_file_order.count("/hsim/episode") == 1


def test_iter_records_one_topic(episode):
    topic = camera_topic(episode.camera, "image")
    recs = list(iter_records(episode.path, topic))
    assert len(recs) == len(episode.rgb) and all(r.kind == "image" and r.rgb is not None for r in recs)


def test_jpeg_images_are_close(tmp_path, rendered):
    truth = write_synthetic_episode(tmp_path, 1, rendered, sim_s=0.5, image_format="jpeg")
    log = read_episode(truth.path)
    assert log.images and all(r.format == "jpeg" for r in log.images)
    for rec in log.images:
        want = truth.rgb[min(truth.rgb, key=lambda t: abs(t - rec.t_s))]
        assert np.abs(rec.rgb.astype(np.int16) - want).mean() < 4.0


# -- crash safety --------------------------------------------------------------------


def test_file_truncated_at_half_reports_recovered_count(tmp_path, episode):
    cut = tmp_path / "episode_7.mcap"
    data = episode.path.read_bytes()
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(TruncatedMcap) as info:
        read_episode(cut)
    msg = str(info.value)
    assert isinstance(info.value, McapReadError)
    assert "\n" not in msg and "truncated" in msg
    n = info.value.recovered_messages
    assert 0 < n < read_episode(episode.path, decode_images=False).message_count
    assert f"recovered {n} messages" in msg
    partial = read_episode(cut, allow_truncated=True)
    assert partial.truncated and partial.message_count == n and partial.outcome is None


def test_open_logger_file_is_readable_up_to_the_last_flush(tmp_path, rendered):
    """What a hard kill leaves: everything before the last flush (<= 1 s of sim time) survives."""
    truth = write_synthetic_episode(tmp_path, 2, rendered, sim_s=3.0, close=False)
    snapshot = tmp_path / "killed.mcap"
    shutil.copyfile(truth.path, snapshot)  # the file as it is on disk while the logger is still open
    truth.logger.close(Outcome(True))
    with pytest.raises(TruncatedMcap):
        read_episode(snapshot)
    partial = read_episode(snapshot, allow_truncated=True)
    assert partial.end_t_s >= 2.0  # flushed each sim second (and at the last flush)
    assert len(partial.joint_states) >= 100


@pytest.mark.parametrize("exc_type", [KeyboardInterrupt, RuntimeError])
def test_exception_inside_with_closes_with_outcome(tmp_path, exc_type):
    with pytest.raises(exc_type):
        with EpisodeLogger(tmp_path, 3, scene="s.xml", perception="oracle") as log:
            for i in range(30):
                log.log_transforms(i * 0.02, {"SquareNut_main": (np.zeros(3), np.array([1.0, 0, 0, 0]))})
            raise exc_type("boom")
    assert log.closed
    out = read_episode(tmp_path / "episode_3.mcap").outcome
    assert out.interrupted is True and out.success is False
    assert out.failure_kind is (FailureKind.INTERRUPTED if exc_type is KeyboardInterrupt else FailureKind.CRASHED)
    assert out.sim_s == pytest.approx(29 * 0.02)


def test_close_is_idempotent_and_logging_after_close_fails(tmp_path):
    log = EpisodeLogger(tmp_path, 4)
    log.close(Outcome(False, Failure(FailureKind.NOT_ON_TARGET, "x")))
    assert log.close(Outcome(True)) is None
    with pytest.raises(RuntimeError, match="closed"):
        log.log_event(0.0, EventMessage(kind=EventKind.GRASP))


# -- scheduling, config, helpers -----------------------------------------------------


def test_due_schedules_follow_the_rate_grid(tmp_path):
    with EpisodeLogger(tmp_path, 5, rates=LogRates(image_rate_hz=4.0, state_rate_hz=50.0)) as log:
        images = states = 0
        for i in range(501):  # 1 s at 2 ms
            t = i * 0.002
            if log.due_state(t):
                log.log_joint_states(t, ["j"], [0.0])
                states += 1
            if log.due_image(t):
                log.log_image(t, "cam", np.zeros((4, 4, 3), np.uint8))
                images += 1
        log.close(Outcome(True))
    assert (images, states) == (5, 51)  # t = 0 and 1 s both included


@pytest.mark.parametrize("kwargs", [{"image_rate_hz": 0.0}, {"state_rate_hz": -1.0}, {"flush_period_s": float("nan")}])
def test_log_rates_are_validated(kwargs):
    (name, value), = kwargs.items()
    with pytest.raises(InvalidConfig, match=name) as info:
        LogRates(**kwargs)
    assert str(value) in str(info.value)


def test_bad_inputs_are_rejected(tmp_path):
    with pytest.raises(InvalidConfig, match="'gif'"):
        EpisodeLogger(tmp_path, 0, encoding=ImageEncoding("gif"))
    with EpisodeLogger(tmp_path, 0) as log:
        with pytest.raises(ValueError, match="uint8"):
            log.log_image(0.0, "cam", np.zeros((4, 4, 3), np.float32))
        with pytest.raises(ValueError, match="3 values for 2"):
            log.log_joint_states(0.0, ["a", "b"], [1.0, 2.0, 3.0])
        with pytest.raises(TypeError, match="DecisionMessage"):
            log.log_decision(0.0, {"pixels_uv": []})
        log.close(Outcome(True))


def test_read_errors_name_the_file(tmp_path):
    with pytest.raises(McapReadError, match="no such file"):
        read_episode(tmp_path / "nope.mcap")
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"not an mcap file at all")
    with pytest.raises(McapReadError, match="not an MCAP file"):
        read_episode(bad)


def test_draw_overlay_marks_keypoints_and_blends_heatmap(rendered):
    rgb = rendered[0]
    out = draw_overlay(rgb, [[64.0, 64.0]], ["k"])
    assert out.shape == rgb.shape and out.dtype == np.uint8
    assert not np.array_equal(out[60:69, 60:69], rgb[60:69, 60:69])
    assert np.array_equal(out[:20, :20], rgb[:20, :20])  # far from the keypoint: untouched
    hm = np.zeros(rgb.shape[:2])
    hm[100, 100] = 1.0
    blended = draw_overlay(rgb, np.zeros((0, 2)), heatmap=hm)
    assert not np.array_equal(blended, rgb)
    with pytest.raises(ValueError, match="heatmap"):
        draw_overlay(rgb, [], heatmap=np.zeros((3, 3)))


def test_quat_from_matrix_matches_camera_rotation(rendered):
    from hsim.log.reader import Pose

    T = rendered[2].T_world_cam
    q = quat_wxyz_from_matrix(T[:3, :3])
    np.testing.assert_allclose(Pose(T[:3, 3], q).matrix(), T, atol=1e-12)


_WRITER_SCRIPT = """
import sys, time
import numpy as np
from hsim.log.writer import EpisodeLogger
log = EpisodeLogger(sys.argv[1], 9)
for i in range(int(sys.argv[2])):
    t = i * 0.02
    log.log_transforms(t, {"SquareNut_main": (np.array([i, 0.0, 0.0]), np.array([1.0, 0.0, 0.0, 0.0]))})
    log.log_joint_states(t, ["robot0_joint1"], [float(i)])
log.flush()
print("flushed", flush=True)
time.sleep(60)
"""


def test_hard_killed_writer_leaves_a_truncated_but_recoverable_file(tmp_path):
    """SIGKILL: no close, no footer; everything up to the last flush is recovered."""
    import signal
    import subprocess
    import sys

    n = 150  # 3 s of sim time at 50 Hz
    proc = subprocess.Popen([sys.executable, "-c", _WRITER_SCRIPT, str(tmp_path), str(n)],
                            stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == "flushed"
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
    path = tmp_path / "episode_9.mcap"
    with pytest.raises(TruncatedMcap, match=f"recovered {2 * n} messages"):
        read_episode(path)
    partial = read_episode(path, allow_truncated=True)
    assert partial.final_poses()["SquareNut_main"].pos_m[0] == n - 1
