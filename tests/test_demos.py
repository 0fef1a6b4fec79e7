"""Demonstrations: collection, self-labelling from the log, checkpoints for the right task."""

from __future__ import annotations

from dataclasses import replace

import mujoco
import numpy as np
import pytest

from hsim.demos.collect import CollectConfig
from hsim.demos.labelling import label_demo, to_dataset
from hsim.errors import CheckpointError, InvalidConfig
from hsim.policies import load_policy
from hsim.policies.checkpoints import check_meta, task_meta
from hsim.scene import load

from .conftest import NUT_SCENE


@pytest.mark.slow
def test_labels_from_the_log_alone(plain_demo_dir) -> None:
    scene = load(NUT_SCENE)
    demo = label_demo(plain_demo_dir / "episode_3.mcap", scene.task)
    n = len(demo.labels)
    assert n >= 60  # ~4 frames per simulated second over ~22 s
    # classes go through every sub-task in order and end with done
    assert list(np.unique(demo.labels)) == [0, 1, 2, 3, 4]
    assert np.all(np.diff(demo.labels) >= 0)
    # the gripper-state segmentation agrees with the expert's own phases: every cut within one frame
    # (the fingers' measured state lags the expert's command by the time they take to move)
    for c in range(1, 5):
        assert abs(int(np.argmax(demo.labels >= c)) - int(np.argmax(demo.expert_phase >= c))) <= 1, c
    assert np.mean(demo.labels == demo.expert_phase) >= 0.95
    # keypoints of the nuts resting on the table at the start project where a fresh reset projects them
    data = mujoco.MjData(scene.model)
    scene.reset(data, 3)
    from hsim.world.truth import keypoints_world

    uv, _ = scene.camera_model(data).project(keypoints_world(scene.model, data, scene.task))
    first = demo.visible[0]
    np.testing.assert_allclose(demo.keypoints_uv[0][first], uv[first], atol=0.5)  # the arm barely moved yet
    ds = to_dataset([demo], scene.task)
    assert ds.images_rgb.shape == (n, 128, 128, 3) and ds.visible.mean() > 0.8
    # every frame carries the fingers' opening; a place's frames (the nut in the hand) are closed ones
    from perception.data.segmentation import gripper_closed

    assert ds.gripper_opening.shape == (n,) and np.all((ds.gripper_opening >= 0) & (ds.gripper_opening <= 1.05))
    assert ds.gripper_opening.max() > 0.9 and np.mean(gripper_closed(ds.gripper_opening) == (ds.labels % 2 == 1)) >= 0.95


def test_collect_refuses_evaluation_seeds(tmp_path) -> None:
    with pytest.raises(InvalidConfig, match="evaluation seeds"):
        CollectConfig(NUT_SCENE, episodes=5, seed=9998, out_dir=tmp_path)


def _tiny_checkpoint(path, meta):
    from perception.learning.task_training import TaskTrainConfig, build_task_model
    from perception.learning.training import save_checkpoint

    model = build_task_model(6, TaskTrainConfig(view="camera", channels=("rgb",), width=0.125))
    return save_checkpoint(path, model, meta)


def test_checkpoint_for_another_task_is_refused(tmp_path) -> None:
    task = load(NUT_SCENE).task
    good = _tiny_checkpoint(tmp_path / "good.pt", task_meta(task))
    assert load_policy("seanet", good, task).checkpoint == good
    other = dict(task_meta(task), task="pick_place_can")
    bad = _tiny_checkpoint(tmp_path / "bad.pt", other)
    with pytest.raises(CheckpointError, match="pick_place_can"):
        load_policy("seanet", bad, task)
    with pytest.raises(CheckpointError, match="keypoints"):
        check_meta(dict(task_meta(task), keypoints=["a"]), task, good)
    (tmp_path / "junk.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError):
        load_policy("seanet", tmp_path / "junk.pt", task)


def test_cli_wrong_checkpoint_is_one_line(tmp_path, capsys) -> None:
    """Through the CLI's ``main`` in this process (tests/test_bad_input.py runs such refusals as processes too)."""
    from hsim.cli import main

    task = load(NUT_SCENE).task
    bad = _tiny_checkpoint(tmp_path / "bad.pt", dict(task_meta(task), task="pick_place_can"))
    code = main(["run", str(NUT_SCENE), "--episodes", "1", "--checkpoint", str(bad), "--out", str(tmp_path / "run")])
    lines = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(lines) == 1 and "pick_place_can" in lines[0], lines


def test_sea_net_policy_decides_in_pixels(tmp_path) -> None:
    """A (untrained) checkpoint behind the interface: shapes, class probabilities, NaN for weak keypoints."""
    from perception.policies.policy import Observation

    task = load(NUT_SCENE).task
    path = _tiny_checkpoint(tmp_path / "tiny.pt", task_meta(task))
    policy = load_policy("seanet", path, task).for_episode(None)
    obs = Observation(rgb=np.zeros((128, 128, 3), np.uint8), depth_m=np.ones((128, 128), np.float32), time_s=0.0,
                      gripper_opening=1.0)
    d = policy.decide(obs)
    assert d.keypoints_uv.shape == (6, 2) and d.class_probs.shape == (5,)
    assert abs(d.class_probs.sum() - 1) < 1e-5 and 0 <= d.confidence <= 1
    with pytest.raises(ValueError, match="trained on"):
        policy.decide(Observation(rgb=np.zeros((64, 64, 3), np.uint8), depth_m=np.ones((64, 64)), time_s=0.0,
                                  gripper_opening=1.0))
    with pytest.raises(ValueError, match="gripper's opening"):  # the class head reads the robot's own state
        policy.decide(replace(obs, gripper_opening=None))


def test_cli_train_without_demonstrations_is_one_line(tmp_path, capsys) -> None:
    from hsim.cli import main

    code = main(["train", str(NUT_SCENE), "--demos", str(tmp_path / "none"), "--out", str(tmp_path / "x.pt")])
    lines = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(lines) == 1 and "does not exist" in lines[0], lines
