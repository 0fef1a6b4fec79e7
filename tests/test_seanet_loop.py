"""SEA Net in the closed loop, with the checkpoint shipped beside the scene."""

from __future__ import annotations

import pytest

from hsim.loop import RunConfig, run_episodes
from hsim.policies.checkpoints import default_checkpoint, load_for_task
from hsim.policies.registry import PERCEPTION_OF_KIND
from hsim.scene import load

from .conftest import NUT_SCENE, REPO


SCENES = [NUT_SCENE, REPO / "scenes" / "nut_assembly_d1.xml", REPO / "scenes" / "nut_assembly_d2.xml",
          REPO / "scenes" / "pick_place_can.xml", REPO / "scenes" / "pick_place_bread.xml",
          REPO / "scenes" / "stack.xml"]

#: Per shipped checkpoint: seeds (S, S+1) whose outcome is known, each solved (success rates belong to
#: benchmarks: `python -m hsim run scenes/TASK.xml --episodes 100 --seed 10000`).
SOLVED_SEEDS = {"nut_assembly": 10000, "nut_assembly_d1": 10000, "nut_assembly_d2": 10000,
                "pick_place_can": 10000, "pick_place_bread": 10000, "stack": 10000}


@pytest.mark.parametrize("scene", SCENES, ids=lambda p: p.stem)
def test_default_checkpoint_is_shipped_small_and_for_this_task(scene) -> None:
    task = load(scene).task
    path = default_checkpoint(task)
    assert path.is_file(), f"{path} missing: train it with the command in the README"
    assert path.stat().st_size < 25e6
    _model, meta = load_for_task(path, task, "sea_net", PERCEPTION_OF_KIND)
    assert max(meta["train_seeds"] + meta["val_seeds"]) < 10000  # never an evaluation seed
    assert meta["val_metrics"]["classification"] >= 0.9


@pytest.mark.slow
@pytest.mark.parametrize("scene", SCENES, ids=lambda p: p.stem)
def test_seanet_solves_seeded_evaluation_episodes(tmp_path, scene) -> None:
    """The shipped checkpoint solves each of its fixed seeds, every sub-task decided, no wrong object held."""
    config = RunConfig(scene=scene, perception="seanet", episodes=2, seed=SOLVED_SEEDS[scene.stem], out_dir=tmp_path,
                       log=False)
    summary = run_episodes(config, progress=False)
    assert summary["successes"] == 2, [e["failure"] for e in summary["episodes_list"]]
    steps = len(load(scene).task.subtasks)  # a decision per sub-task, and the one that sees it done
    assert all(e["stats"]["decisions"] >= steps + 1 for e in summary["episodes_list"])
    assert all(e["stats"]["wrong_object"] == 0 for e in summary["episodes_list"])


def test_latency_benchmark_refuses_a_missing_checkpoint_in_one_line(tmp_path) -> None:
    import subprocess
    import sys
    from pathlib import Path

    script = Path(__file__).resolve().parents[1] / "benchmarks" / "seanet_latency.py"
    proc = subprocess.run([sys.executable, str(script), "--compare", str(tmp_path / "nope.seanet.pt")],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert lines and "nope.seanet.pt does not exist" in lines[-1] and "Traceback" not in proc.stderr


@pytest.mark.slow
def test_a_heightmap_checkpoint_keeps_working_with_the_camera_at_another_resolution(tmp_path) -> None:
    """The shipped nut assembly checkpoint reads a calibrated heightmap: with the perception camera at 192x144
    (not square, not its training 128x128) it loads and solves its fixed seed, not retrained."""
    from .conftest import scene_with_task_edit

    def resize(task: dict) -> None:
        task["camera"]["width"], task["camera"]["height"] = 192, 144

    scene = scene_with_task_edit(tmp_path, NUT_SCENE, resize)
    task = load(scene).task
    assert (task.camera.width, task.camera.height) == (192, 144)
    _model, meta = load_for_task(default_checkpoint(load(NUT_SCENE).task), task, "sea_net", PERCEPTION_OF_KIND)
    assert meta["image_hw"] == [128, 128] and meta["view"]["kind"] == "heightmap"
    config = RunConfig(scene=scene, perception="seanet", checkpoint=default_checkpoint(load(NUT_SCENE).task),
                       episodes=1, seed=SOLVED_SEEDS["nut_assembly"], out_dir=tmp_path / "run", log=False)
    summary = run_episodes(config, progress=False)
    assert summary["successes"] == 1, summary["episodes_list"][0]["failure"]


def test_a_checkpoint_that_reads_camera_pixels_refuses_another_resolution(tmp_path) -> None:
    from hsim.errors import CheckpointError
    from hsim.policies.checkpoints import check_meta, reads_camera_pixels, task_meta

    from .conftest import scene_with_task_edit

    def resize(task: dict) -> None:
        task["camera"]["width"], task["camera"]["height"] = 192, 144

    trained_on = load(NUT_SCENE).task
    task = load(scene_with_task_edit(tmp_path, NUT_SCENE, resize)).task
    camera_view = {**task_meta(trained_on), "view": {"kind": "camera", "channels": ["rgb"]}}
    assert reads_camera_pixels(camera_view) and reads_camera_pixels(task_meta(trained_on))  # no view: the RGB
    for meta in (camera_view, task_meta(trained_on)):
        with pytest.raises(CheckpointError, match=r"image_hw \[128, 128\], but this scene's task has \[144, 192\]"):
            check_meta(meta, task, tmp_path / "c.pt")
    heightmap = {**task_meta(trained_on), "view": {"kind": "heightmap"}}
    check_meta(heightmap, task, tmp_path / "c.pt")  # bound to its grid, not to the camera's size
    with pytest.raises(CheckpointError, match="camera"):  # another camera is still another checkpoint's
        check_meta({**heightmap, "camera": "agentview"}, task, tmp_path / "c.pt")


def test_a_height_only_checkpoint_decides_without_the_rgb_image_exactly_as_with_it() -> None:
    """The loop renders RGB only for a policy that reads it: the shipped nut checkpoint reads the depth alone."""
    import os

    os.environ.setdefault("MUJOCO_GL", "egl")
    import mujoco
    import numpy as np

    from hsim.policies import load_policy
    from hsim.world.render import CameraRenderer
    from perception.policies.policy import Observation

    scene = load(NUT_SCENE)
    policy = load_policy("seanet", None, scene.task, num_threads=1).for_episode(None)
    assert policy.needs_rgb is False
    cam = scene.task.camera
    data = mujoco.MjData(scene.model)
    with CameraRenderer(scene.model, cam.name, cam.width, cam.height) as renderer:
        for seed in (20000, 20001):
            scene.reset(data, seed)
            frame = dict(depth_m=renderer.depth_m(data), time_s=0.0, camera=scene.camera_model(data),
                         gripper_opening=1.0)
            with_rgb = policy.decide(Observation(rgb=renderer.rgb(data), **frame))
            without = policy.decide(Observation(rgb=None, **frame))
            assert with_rgb.subtask == without.subtask
            np.testing.assert_array_equal(with_rgb.keypoints_uv, without.keypoints_uv)
