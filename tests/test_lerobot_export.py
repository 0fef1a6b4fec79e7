"""``hsim export --lerobot``: a real demonstration as a LeRobot v3.0 dataset, read back with pyarrow, pandas and
PyAV (the layout LeRobot 0.4's ``LeRobotDataset`` reads; ``benchmarks/lerobot_check.py`` loads it with LeRobot
itself, in LeRobot's own environment)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from hsim.cli import main

from .conftest import NUT_SCENE

av = pytest.importorskip("av", reason='the export needs the extra: pip install -e ".[lerobot]"')
pq = pytest.importorskip("pyarrow.parquet")
pd = pytest.importorskip("pandas")

VIDEO = "observation.images.hsim_perception"


@pytest.fixture(scope="module")
def exported(plain_demo_dir, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("lerobot") / "nut_assembly"
    assert main(["export", str(plain_demo_dir), "--lerobot", str(out), "--json"]) == 0
    return out


def _psnr_db(a: np.ndarray, b: np.ndarray) -> float:
    mse = float(np.mean((a.astype(np.float64) - b.astype(np.float64)) ** 2))
    return float("inf") if mse == 0 else 10.0 * np.log10(255.0 ** 2 / mse)


def test_the_layout_is_lerobot_v3(exported) -> None:
    info = json.loads((exported / "meta" / "info.json").read_text())
    assert info["codebase_version"] == "v3.0" and info["total_episodes"] == 1 and info["fps"] == 4
    for key, ft in info["features"].items():
        if ft["names"] is not None and ft["dtype"] != "video":  # a name per value, or per axis (depth)
            assert len(ft["names"]) == (ft["shape"][0] if len(ft["shape"]) == 1 else len(ft["shape"])), key
    data = pq.read_table(exported / "data" / "chunk-000" / "file-000.parquet")
    assert info["total_frames"] == data.num_rows
    assert set(data.column_names) == set(info["features"]) - {VIDEO}
    episodes = pq.read_table(exported / "meta" / "episodes" / "chunk-000" / "file-000.parquet").to_pylist()
    assert [(e["dataset_from_index"], e["dataset_to_index"], e["length"]) for e in episodes] == \
        [(0, data.num_rows, data.num_rows)]
    assert episodes[0][f"videos/{VIDEO}/to_timestamp"] == pytest.approx(data.num_rows / 4)
    assert episodes[0]["hsim/success"] is True and len(episodes[0]["hsim/T_world_cam"]) == 16
    tasks, subtasks = pd.read_parquet(exported / "meta" / "tasks.parquet"), pd.read_parquet(
        exported / "meta" / "subtasks.parquet")
    assert tasks.iloc[0].name.startswith("nut_assembly: pick SquareNut") and int(tasks.iloc[0]["task_index"]) == 0
    assert list(subtasks.index) == [*info["hsim"]["subtasks"]] and subtasks.iloc[4].name == "done"
    stats = json.loads((exported / "meta" / "stats.json").read_text())
    assert np.asarray(stats[VIDEO]["mean"]).shape == (3, 1, 1)
    assert len(stats["observation.state"]["mean"]) == info["features"]["observation.state"]["shape"][0]


def test_the_export_reads_back_as_the_log(exported, plain_demo_dir) -> None:
    """Frames within the codec's loss (min PSNR >= 35 dB), depth exactly as rendered at the logged state,
    the robot's joints as logged, each frame's sub-task as hsim labels it, timestamps on the fps grid."""
    from hsim.demos.labelling import label_demo
    from hsim.demos.rerender import FrameRenderer
    from hsim.scene import load

    scene = load(NUT_SCENE)
    demo = label_demo(plain_demo_dir / "episode_3.mcap", scene.task)
    data = pq.read_table(exported / "data" / "chunk-000" / "file-000.parquet")
    n = data.num_rows
    assert n == len(demo.t_s)
    np.testing.assert_array_equal(data["timestamp"].to_numpy(), (np.arange(n) / 4).astype(np.float32))
    np.testing.assert_allclose(demo.t_s - demo.t_s[0], np.arange(n) / 4, atol=1e-4)  # the log's own times
    with av.open(str(exported / "videos" / VIDEO / "chunk-000" / "file-000.mp4")) as video:
        frames = list(video.decode(video=0))
    assert len(frames) == n
    assert [round(float(f.pts * f.time_base), 4) for f in frames] == [round(k / 4, 4) for k in range(n)]
    psnr = [_psnr_db(f.to_ndarray(format="rgb24"), demo.images_rgb[k]) for k, f in enumerate(frames)]
    assert min(psnr) >= 35.0, min(psnr)
    depth = np.asarray(data["observation.depth"].to_pylist(), dtype=np.float32)
    state = np.asarray(data["observation.state"].to_pylist(), dtype=np.float32)
    arm = list(scene.task.robot.arm_joints)
    with FrameRenderer(scene, rgb=False) as renderer:
        for k in (0, n // 2, n - 1):
            np.testing.assert_array_equal(depth[k], renderer.render(demo.states[k]).depth_m)
            np.testing.assert_array_equal(state[k, :len(arm)],
                                          np.float32([demo.states[k].joint_qpos[j] for j in arm]))
    np.testing.assert_array_equal(data["subtask_index"].to_numpy(), demo.labels)
    action = np.asarray(data["action"].to_pylist(), dtype=np.float32)
    np.testing.assert_array_equal(action[:-1, :len(arm)], state[1:, :len(arm)])  # the next frame's joints
    assert set(np.unique(action[:, -1])) == {0.0, 1.0}  # the gripper closed at some frames, open at others


def test_each_frame_carries_the_wrench_its_log_measured(exported, plain_demo_dir) -> None:
    """``observation.wrench``: at every frame the contact wrench ``/hsim/wrist`` logged at that time."""
    from hsim.log.reader import read_episode

    info = json.loads((exported / "meta" / "info.json").read_text())
    assert info["features"]["observation.wrench"]["names"][0] == "force_x_N"
    data = pq.read_table(exported / "data" / "chunk-000" / "file-000.parquet")
    wrench = np.asarray(data["observation.wrench"].to_pylist(), dtype=np.float32)
    log = read_episode(plain_demo_dir / "episode_3.mcap", decode_images=False)
    by_t = {round(r.t_s, 6): r.message for r in log.wrist}
    label_t = [round(r.t_s, 6) for r in log.labels]
    assert wrench.shape == (len(label_t), 6)
    want = np.float32([[*by_t[t].external_force_world_N, *by_t[t].external_torque_site_Nm] for t in label_t])
    np.testing.assert_array_equal(wrench, want)
    stats = json.loads((exported / "meta" / "stats.json").read_text())
    assert len(stats["observation.wrench"]["mean"]) == 6


def test_a_log_without_wrist_samples_exports_without_the_wrench(plain_demo_dir, tmp_path) -> None:
    """A demonstration logged before ``/hsim/wrist`` existed (the topic filtered out here) still exports."""
    from mcap.reader import make_reader
    from mcap.writer import Writer

    old = tmp_path / "old_demos"
    old.mkdir()
    shutil.copy(plain_demo_dir / "summary.json", old / "summary.json")  # (files are found by name in the folder)
    with open(plain_demo_dir / "episode_3.mcap", "rb") as src, open(old / "episode_3.mcap", "wb") as dst:
        reader, writer = make_reader(src), Writer(dst)
        writer.start()
        schemas, channels = {}, {}
        for schema, channel, message in reader.iter_messages():
            if channel.topic == "/hsim/wrist":
                continue
            if schema.id not in schemas:
                schemas[schema.id] = writer.register_schema(schema.name, schema.encoding, schema.data)
            if channel.id not in channels:
                channels[channel.id] = writer.register_channel(channel.topic, channel.message_encoding,
                                                               schemas[schema.id], channel.metadata)
            writer.add_message(channels[channel.id], message.log_time, message.data, message.publish_time)
        writer.finish()
    out = tmp_path / "dataset"
    assert main(["export", str(old), "--lerobot", str(out), "--json"]) == 0
    info = json.loads((out / "meta" / "info.json").read_text())
    assert "observation.wrench" not in info["features"] and "observation.state" in info["features"]
    assert "observation.wrench" not in pq.read_table(out / "data" / "chunk-000" / "file-000.parquet").column_names


def test_bad_input_is_one_line_and_leaves_no_dataset(tmp_path, short_scene, exported, capsys) -> None:
    from hsim.loop import RunConfig, run_episodes

    run_dir = tmp_path / "a_run"  # a `hsim run` folder: its episode has no labelled camera stream
    run_episodes(RunConfig(scene=short_scene, perception="oracle", episodes=1, seed=0, out_dir=run_dir,
                           log_process=False), progress=False)
    (tmp_path / "empty").mkdir()
    cases = [
        ((str(tmp_path / "missing"), "--lerobot", str(tmp_path / "o1")), "is not a folder of demonstrations"),
        ((str(tmp_path / "empty"), "--lerobot", str(tmp_path / "o2")), "has no summary.json"),
        ((str(run_dir), "--lerobot", str(tmp_path / "o3")), "has no /hsim/label messages"),
        ((str(run_dir), "--lerobot", str(exported)), "exists"),
        ((str(run_dir),), "--lerobot OUT"),
    ]
    for argv, expect in cases:
        capsys.readouterr()
        code = main(["export", *argv])
        err = [ln for ln in capsys.readouterr().err.strip().splitlines() if "episode/s]" not in ln]  # (the bar)
        assert code == 2 and len(err) == 1 and expect in err[0], (argv, err)
    assert not any(p.name.startswith((".o", "o")) for p in tmp_path.iterdir())  # nothing half-written
    assert (exported / "meta" / "info.json").is_file()  # an existing dataset is left as it was
