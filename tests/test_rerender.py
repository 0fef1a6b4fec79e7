"""Re-rendered demonstrations: the logged frame again, labels that follow the camera, randomised episodes."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from hsim.demos.labelling import label_demo
from hsim.demos.rerender import FrameRenderer, appearance_seed, demo_views, turn_seed
from hsim.world.randomize import load_task_randomization
from hsim.scene import load
from hsim.world.task import task_path_for
from perception.geometry.views import ViewSpec

from .conftest import NUT_SCENE, REPO


@pytest.fixture(scope="module")
def plain_demo(plain_demo_dir):
    """The shared demonstration of the scene as it is (no randomisation), labelled."""
    return label_demo(plain_demo_dir / "episode_3.mcap", load(NUT_SCENE).task)


def _handle_hits(data, n: int, seg: np.ndarray, scene, handles: list[str]) -> tuple[int, int]:  # noqa: ANN001
    """(labels on their own nut's pixels, visible handle labels) of sample ``n``."""
    hits = trials = 0
    for name in handles:
        k = scene.task.keypoint_index(name)
        if data.visible[n, k]:
            c, row = np.rint(data.keypoints_uv[n, k]).astype(int)
            trials += 1
            hits += int(seg[row, c] == scene.body_id(scene.task.keypoints[k].body))
    return hits, trials


@pytest.mark.slow
def test_a_rerendered_frame_reproduces_the_logged_one(plain_demo) -> None:
    with FrameRenderer(load(NUT_SCENE)) as r:
        worst = 0
        for i in range(0, len(plain_demo.labels), 10):
            got = r.render(plain_demo.states[i]).rgb.astype(int)
            worst = max(worst, int(np.abs(got - plain_demo.images_rgb[i].astype(int)).max()))
    assert worst <= 2, worst


def test_a_colourless_renderer_gives_the_depth_and_segmentation_of_the_loops(plain_demo) -> None:
    """FrameRenderer(rgb=False) renders one sample per pixel; the loop's renderer multisamples. Depth and
    segmentation must be the same to the pixel, or training images would differ from what the robot sees."""
    import mujoco

    from hsim.world.render import CameraRenderer

    scene = load(NUT_SCENE)
    cam = scene.task.camera
    with FrameRenderer(scene, rgb=False) as plain, \
            CameraRenderer(scene.model, cam.name, cam.width, cam.height) as loops:
        assert plain.renderer.antialias is False and loops.antialias is True
        data = mujoco.MjData(scene.model)
        for i in range(0, len(plain_demo.labels), 15):
            frame = plain.render(plain_demo.states[i])
            data.qpos[:], data.qvel[:] = plain.data.qpos, 0.0
            mujoco.mj_forward(scene.model, data)
            np.testing.assert_array_equal(frame.depth_m, loops.depth_m(data))
            np.testing.assert_array_equal(frame.segmentation_body, loops.segmentation_body(data))


@pytest.mark.slow
def test_drawn_appearances_keep_their_labels(plain_demo) -> None:
    """Under drawn appearances (moved camera, clutter, light) each visible handle's label lies on its nut.

    The first frame only: the arm is still up, so no finger lies over a handle (a label inside the
    visibility window may sit under a finger's edge once the hand is at the nut).
    """
    randomization = load_task_randomization(task_path_for(NUT_SCENE))
    scene = load(NUT_SCENE, randomization=randomization)
    handles = [k.name for k in scene.task.keypoints if k.name.endswith("_handle")]
    draws = 12
    with FrameRenderer(scene) as r:
        data = demo_views(plain_demo, r, ViewSpec(), np.array([0]), appearances=draws)
        hits = trials = 0
        for n in range(draws):
            seed = None if n == 0 else appearance_seed(plain_demo.seed, 0, n)
            h, t = _handle_hits(data, n, r.render(plain_demo.states[0], seed).segmentation_body, scene, handles)
            hits, trials = hits + h, trials + t
    assert trials >= 16 and hits / trials >= 0.95, (hits, trials)
    moved = [not np.allclose(data.T_world_cam[i], data.T_world_cam[0]) for i in range(1, draws)]
    assert sum(moved) >= draws // 2  # drawn appearances moved the camera, and the labels followed it


@pytest.mark.slow
def test_turned_objects_carry_their_labels(plain_demo) -> None:
    """With turn_objects the drawn samples of the first frame (the hand up, both nuts resting) turn
    both nuts; each visible handle's label turns with its nut and still lies on its nut's pixels."""
    randomization = load_task_randomization(task_path_for(NUT_SCENE))
    scene = load(NUT_SCENE, randomization=randomization)
    handles = [k.name for k in scene.task.keypoints if k.name.endswith("_handle")]
    centres = [k.replace("_handle", "_center") for k in handles]
    draws = 8
    with FrameRenderer(scene) as r:
        data = demo_views(plain_demo, r, ViewSpec(), np.array([0]), appearances=draws, turn_objects=True)
        hits = trials = 0
        for n in range(1, draws):
            seed = appearance_seed(plain_demo.seed, 0, n)
            seg = r.render(plain_demo.states[0], seed, turn_seed(seed)).segmentation_body
            h, t = _handle_hits(data, n, seg, scene, handles)
            hits, trials = hits + h, trials + t
    assert trials >= 8 and hits / trials >= 0.95, (hits, trials)
    world = data.keypoints_world_m
    for h, c in zip(handles, centres):
        kh, kc = scene.task.keypoint_index(h), scene.task.keypoint_index(c)
        # the centre stays, the handle turns about it at the nut's own distance
        np.testing.assert_allclose(world[1:, kc], np.repeat(world[:1, kc], draws - 1, 0), atol=1e-9)
        radius = np.linalg.norm(world[:, kh] - world[:, kc], axis=1)
        np.testing.assert_allclose(radius, radius[0], atol=1e-6)
        assert np.ptp(np.arctan2(*(world[:, kh, :2] - world[:, kc, :2]).T[::-1])) > 1.0  # really turned
    # without the flag the drawn samples keep the logged pose
    with FrameRenderer(scene) as r:
        plain = demo_views(plain_demo, r, ViewSpec(), np.array([0]), appearances=3)
    np.testing.assert_allclose(plain.keypoints_world_m, np.repeat(plain.keypoints_world_m[:1], 3, 0))


def test_appearance_seeds_are_their_own_stream() -> None:
    seeds = {appearance_seed(s, f, d) for s in range(3) for f in range(20) for d in range(4)}
    assert len(seeds) == 240 and all(0 <= s < 2**31 for s in seeds)


@pytest.mark.slow
def test_randomized_episodes_are_deterministic_and_record_their_appearance(tmp_path) -> None:
    from hsim.log.reader import read_episode
    from hsim.loop import RunConfig, run_episodes

    runs = []
    for name in ("a", "b"):
        config = RunConfig(scene=NUT_SCENE, perception="oracle", episodes=1, seed=10003, out_dir=tmp_path / name,
                           randomize=True)
        summary = run_episodes(config, progress=False)
        log = read_episode(tmp_path / name / "episode_10003.mcap", decode_images=False)
        runs.append((summary["episodes_list"][0], log.outcome.appearance))
    (e1, a1), (e2, a2) = runs
    assert a1 == a2 and a1["seed"] == 10003 and a1["layout"] is not None
    assert (e1["success"], e1["sim_s"], e1["failure_kind"]) == (e2["success"], e2["sim_s"], e2["failure_kind"])
    assert e1["success"], e1["failure"]


def test_robustness_refuses_bad_input_in_one_line(tmp_path, capsys) -> None:
    """Each case through the CLI's ``main`` (what ``python -m hsim`` runs), the first also as a real process."""
    from hsim.cli import main

    bad = tmp_path / "v.json"
    bad.write_text(json.dumps({"variants": {"x": {"light": {"lights": [0], "intensity_scale": [2, 1]}}}}))
    cases = [
        ["--variants", str(tmp_path / "missing.json")],
        ["--variants", str(bad)],
        ["--names", "no_such_variant"],
        ["--episodes", "0"],
        ["--checkpoint", str(tmp_path / "none.pt")],
    ]
    for i, extra in enumerate(cases):
        argv = ["robustness", str(NUT_SCENE), "--out", str(tmp_path / "out"), *extra]
        if i == 0:
            proc = subprocess.run([sys.executable, "-m", "hsim", *argv], capture_output=True, text=True, cwd=REPO,
                                  timeout=300)
            code, err = proc.returncode, proc.stderr
        else:
            capsys.readouterr()
            code, err = main(argv), capsys.readouterr().err
        lines = err.strip().splitlines()
        assert code == 2 and len(lines) == 1 and "Traceback" not in err, (extra, err)
        assert lines[0].startswith("hsim robustness: error: "), (extra, err)


def test_a_moved_camera_variant_gets_a_moved_scene_file(tmp_path) -> None:
    """The camera is moved once per variant into a copy of the scene, within the variant's range."""
    import mujoco

    from hsim.tools.robustness import moved_camera_scene

    spec = {"name": "hsim_perception", "translation_m": [0.03, 0.03], "rotation_deg": [3.0, 3.0]}
    moved, moved_m, turned_deg = moved_camera_scene(NUT_SCENE, spec, "moved_camera", tmp_path)
    assert moved.is_file() and task_path_for(moved).is_file()
    assert abs(moved_m - 0.03) < 1e-6 and abs(turned_deg - 3.0) < 1e-3
    again = moved_camera_scene(NUT_SCENE, spec, "moved_camera", tmp_path / "b")
    assert again[1:] == (moved_m, turned_deg)  # drawn from the variant's name: the same every time
    a, b = load(NUT_SCENE), load(moved)
    da, db = mujoco.MjData(a.model), mujoco.MjData(b.model)
    a.reset(da, 0)
    b.reset(db, 0)
    Ta, Tb = a.camera_model(da).T_world_cam, b.camera_model(db).T_world_cam
    assert abs(np.linalg.norm(Ta[:3, 3] - Tb[:3, 3]) - 0.03) < 1e-5
    np.testing.assert_array_equal(da.qpos, db.qpos)  # nothing but the camera moved
