"""The closed-loop Transporter baseline: the task's order, role targets, training, checkpoints, the loop."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from hsim.errors import CheckpointError
from hsim.failures import FailureKind
from hsim.loop import Resources, RunConfig, run_episode
from hsim.policies import load_policy
from hsim.policies.checkpoints import task_meta
from hsim.actions.order import next_subtask, record_states
from hsim.scene import load
from perception.data.keypoint_data import KeypointDataset
from perception.learning.task_training import TaskTrainConfig, build_task_model, role_metrics, role_targets, train_on_task
from perception.policies.transporter_policy import SubtaskStep

from .conftest import NUT_SCENE, REPO

STEPS = [SubtaskStep("pick_A", (0, 1), (0, 1)), SubtaskStep("place_A", (2,), (2,)),
         SubtaskStep("pick_B", (3, 4), (0, 1)), SubtaskStep("place_B", (5,), (2,))]
SUBTASK_KEYPOINTS = [list(s.keypoints) for s in STEPS]
SUBTASK_ROLES = [list(s.roles) for s in STEPS]


def test_task_order_from_the_robots_own_record() -> None:
    task = load(NUT_SCENE).task
    A, B = (o.name for o in task.objects)

    def order(held, placed):
        return next_subtask(task, record_states(task, held, placed))

    assert order(None, ()) == 0
    assert order(A, ()) == 1
    assert order(None, (A,)) == 2
    assert order(B, (A,)) == 3
    assert order(None, (A, B)) is None
    # holding an object only ever leads to its own place, whatever was placed before
    assert order(B, ()) == 3
    # a missed grasp (nothing held, nothing placed) asks for the same pick again
    assert order(None, ()) == order(None, [])


def _frames(labels: list[int]) -> KeypointDataset:
    n = len(labels)
    rng = np.random.default_rng(0)
    uv = rng.uniform(10, 118, (n, 6, 2)).astype(np.float32)
    return KeypointDataset(np.zeros((n, 128, 128, 3), np.uint8), uv, np.asarray(labels, np.int64),
                           np.ones((n, 6), bool), np.zeros(n, np.int64), tuple("abcdef"))


def test_role_targets_follow_the_active_subtask() -> None:
    data = _frames([0, 1, 2, 3, 4])
    data.visible[2, 4] = False
    uv, vis = role_targets(data.labels, data.keypoints_uv, data.visible, SUBTASK_KEYPOINTS, SUBTASK_ROLES, 3)
    np.testing.assert_array_equal(uv[0, :2], data.keypoints_uv[0, [0, 1]])
    np.testing.assert_array_equal(uv[1, 2], data.keypoints_uv[1, 2])  # a place answers on the place channel
    np.testing.assert_array_equal(uv[2, 0], data.keypoints_uv[2, 3])
    np.testing.assert_array_equal(uv[3, 2], data.keypoints_uv[3, 5])
    assert vis.tolist() == [[True, True, False], [False, False, True], [True, False, False],
                            [False, False, True], [False, False, False]]


def test_role_metrics_score_the_active_keypoints_only() -> None:
    data = _frames([0, 0, 1, 3, 4, 4])
    uv, _ = role_targets(data.labels, data.keypoints_uv, data.visible, SUBTASK_KEYPOINTS, SUBTASK_ROLES, 3)
    perfect = role_metrics(uv, data, SUBTASK_KEYPOINTS, SUBTASK_ROLES)
    assert perfect.overall_strict == 1.0 and perfect.frames == 4  # done frames are not counted
    assert np.isnan(perfect.classification)
    off = uv.copy()
    off[0, 1] += 6.0  # the centre of the first pick, 6 px off: fails sigma 2, passes sigma 20
    m = role_metrics(off, data, SUBTASK_KEYPOINTS, SUBTASK_ROLES)
    assert m.overall_strict == 0.75 and m.overall_lenient == 1.0
    assert m.per_head_strict[1] == 0.5 and m.per_head_strict[0] == 1.0
    # the roles a sub-task does not use do not matter, wherever they point
    junk = uv.copy()
    junk[2, :2] = -50.0
    junk[0, 2] = -50.0
    assert role_metrics(junk, data, SUBTASK_KEYPOINTS, SUBTASK_ROLES).overall_strict == 1.0


def _dot_frames(n: int, seed: int) -> KeypointDataset:
    """A bright dot where the active sub-task acts: learnable in a few steps."""
    rng = np.random.default_rng(seed)
    data = _frames([int(c) for c in rng.integers(0, 5, n)])
    data.keypoints_uv[:] = rng.uniform(20, 108, data.keypoints_uv.shape).round()
    for i in range(n):
        for j, k in enumerate(SUBTASK_KEYPOINTS[data.labels[i]] if data.labels[i] < 4 else []):  # colour by role order
            u, v = data.keypoints_uv[i, k].astype(int)
            data.images_rgb[i, v - 2:v + 3, u - 2:u + 3, j] = 255
    return data


def test_transporter_trains_on_role_frames_and_learns() -> None:
    train = _dot_frames(24, 1)
    config = TaskTrainConfig(model="transporter", view="camera", channels=("rgb",), width=0.125, steps=24,
                             eval_every=3, patience=0, val_stride=1, batch_size=8, lr=3e-3, augment=False,
                             num_threads=1, progress=False)
    with pytest.raises(ValueError, match="subtask_roles"):
        train_on_task(train, train, SUBTASK_KEYPOINTS, config)
    result = train_on_task(train, _dot_frames(8, 2), SUBTASK_KEYPOINTS, config, SUBTASK_ROLES)
    assert result.model.kind == "transporter" and result.model.config.channels == 3
    losses = [h["train_loss"] for h in result.history]
    assert losses[-1] < 0.8 * losses[0], losses
    assert all(np.isnan(h["classification"]) for h in result.history)


def test_train_config_refuses_an_unknown_model() -> None:
    with pytest.raises(ValueError, match="model must be one of"):
        TaskTrainConfig(model="yolo")


def _transporter_checkpoint(path, meta):
    from perception.learning.training import save_checkpoint

    config = TaskTrainConfig(model="transporter", view="camera", channels=("rgb",), width=0.125)
    return save_checkpoint(path, build_task_model(6, config), meta)


def test_checkpoint_kinds_are_not_interchangeable(tmp_path) -> None:
    task = load(NUT_SCENE).task
    path = _transporter_checkpoint(tmp_path / "t.pt", task_meta(task))
    assert load_policy("transporter", path, task).for_episode(None).model.kind == "transporter"
    with pytest.raises(CheckpointError, match="--perception transporter"):
        load_policy("seanet", path, task)
    with pytest.raises(CheckpointError, match="--perception seanet"):
        load_policy("transporter", REPO / "scenes" / "nut_assembly.seanet.pt", task)
    with pytest.raises(CheckpointError, match="needs --checkpoint"):
        load_policy("transporter", None, task)


def test_cli_transporter_without_checkpoint_is_one_line(tmp_path) -> None:
    proc = subprocess.run([sys.executable, "-m", "hsim", "run", str(NUT_SCENE), "--perception", "transporter",
                           "--episodes", "1", "--no-log", "--out", str(tmp_path / "run")],
                          capture_output=True, text=True, cwd=REPO)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "needs --checkpoint" in lines[0] and "Traceback" not in proc.stderr


def test_cli_train_bad_option_is_one_line(tmp_path) -> None:
    proc = subprocess.run([sys.executable, "-m", "hsim", "train", str(NUT_SCENE), "--model", "transporter",
                           "--steps", "0", "--demos", str(tmp_path)], capture_output=True, text=True, cwd=REPO)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "steps" in lines[0] and "Traceback" not in proc.stderr


class _Recorder:
    """The oracle, recording what the robot told perception of itself at every decision."""

    def __init__(self, inner) -> None:
        self.inner, self.name, self.seen = inner, inner.name, []
        self.needs_segmentation = inner.needs_segmentation

    def decide(self, observation):
        d = self.inner.decide(observation)
        self.seen.append((observation.held_object, observation.placed_objects, d.subtask))
        return d


@pytest.mark.slow
def test_task_order_agrees_with_the_oracle_through_an_episode(tmp_path) -> None:
    """The robot's own record, fed through the order, names the sub-task the oracle sees from the simulator."""
    config = RunConfig(scene=NUT_SCENE, perception="oracle", episodes=1, seed=10002, out_dir=tmp_path, log=False)
    recorders = []

    with Resources(config) as res:
        def factory(ep):
            recorders.append(_Recorder(res.policy.for_episode(ep)))
            return recorders[-1]

        entry = run_episode(config, 10002, res, policy_for=factory)
        task = res.scene.task
    assert entry["success"], entry["failure"]
    seen = recorders[0].seen
    assert [next_subtask(task, record_states(task, held, placed)) for held, placed, _ in seen] == \
        [s for _, _, s in seen]
    assert seen[0][:2] == (None, ()) and seen[-1][:2] == (None, ("SquareNut", "RoundNut"))


@pytest.mark.slow
def test_untrained_transporter_runs_the_loop_and_its_failure_is_classified(tmp_path, capsys) -> None:
    from hsim.cli import main

    task = load(NUT_SCENE).task
    path = _transporter_checkpoint(tmp_path / "t.pt", task_meta(task))
    code = main(["run", str(NUT_SCENE), "--perception", "transporter", "--checkpoint", str(path), "--episodes", "1",
                 "--out", str(tmp_path / "run"), "--json"])
    out = capsys.readouterr()
    assert code == 0, out.err[-2000:]
    summary = json.loads(out.out)
    assert summary["perception"] == "transporter" and summary["successes"] == 0
    # Untrained, every role channel's softmax is spread out: its read-out mass stays under the policy's threshold,
    # so the first sub-task of the order (the square nut's pick) gets no keypoint and the loop looks again, until
    # max_looks unsure looks in a row end the episode, before any IK or motion towards a nut.
    (ep,) = summary["episodes_list"]
    max_looks = summary["config"]["max_looks"]
    assert ep["failure_kind"] == FailureKind.UNSURE_PERCEPTION.value, ep["failure"]
    assert summary["failures_by_kind"] == {FailureKind.UNSURE_PERCEPTION.value: 1}
    assert ep["failure"] == (f"perception: no valid depth at SquareNut_handle, SquareNut_center for {max_looks} looks "
                             f"in a row (pick_SquareNut)")
    assert ep["stats"]["decisions"] == max_looks == 3 and ep["stats"]["ik_time"] == {"n": 0}
    assert ep["sim_s"] == 0.0 and not ep["success"]
    # the episode's log holds those decisions, keypoints unknown, and the same outcome
    from hsim.log.reader import read_episode

    log = read_episode(tmp_path / "run" / "episode_10000.mcap", decode_images=False)
    assert [d.message.sub_task for d in log.decisions] == ["pick_SquareNut"] * max_looks
    assert [d.message.pixels_uv for d in log.decisions] == [[[None, None], [None, None]]] * max_looks
    assert (log.outcome.success, log.outcome.failure_kind, log.outcome.failure) == \
        (False, FailureKind.UNSURE_PERCEPTION.value, ep["failure"])


def test_transporter_policy_answers_the_ordered_subtask_on_its_role_channels(tmp_path) -> None:
    import torch

    from perception.networks.baselines import TransporterConfig, TransporterPickNet
    from perception.policies.policy import KeypointGeometry, Observation
    from perception.networks.sea_net import argmax_uv
    from perception.policies.sea_net_policy import PolicyConfig
    from perception.learning.training import _to_tensor
    from perception.policies.transporter_policy import TransporterPolicy as Policy

    task = load(NUT_SCENE).task
    path = _transporter_checkpoint(tmp_path / "t.pt", task_meta(task))
    loaded = load_policy("transporter", path, task).for_episode(None)
    policy = Policy(loaded.model, loaded.steps, loaded.next_step, KeypointGeometry.unknown(6), (128, 128),
                    PolicyConfig(min_keypoint_mass=0.0))
    rgb = np.random.default_rng(0).integers(0, 255, (128, 128, 3), dtype=np.uint8)

    def decide(held, placed):
        return policy.decide(Observation(rgb=rgb, depth_m=np.ones((128, 128), np.float32), time_s=0.0,
                                         held_object=held, placed_objects=placed))

    with torch.no_grad():
        role_uv, _ = argmax_uv(policy.model(_to_tensor(rgb[None], False)), policy.model.config.subpixel_radius)
    d = decide(None, ())
    assert d.subtask_name == "pick_SquareNut" and d.class_probs is None and d.confidence == 1.0
    assert np.isfinite(d.keypoints_uv).all(1).tolist() == [True, True, False, False, False, False]
    np.testing.assert_allclose(d.keypoints_uv[:2], role_uv[0, :2].numpy(), atol=1e-4)
    d = decide("SquareNut", ())
    assert d.subtask_name == "place_SquareNut_peg1"
    np.testing.assert_allclose(d.keypoints_uv[2], role_uv[0, 2].numpy(), atol=1e-4)  # the place channel
    assert decide(None, ("SquareNut",)).subtask_name == "pick_RoundNut"
    np.testing.assert_allclose(decide(None, ("SquareNut",)).keypoints_uv[3:5], role_uv[0, :2].numpy(), atol=1e-4)
    assert decide(None, ("SquareNut", "RoundNut")).done
    # untrained, the default mass threshold leaves every keypoint unknown: the runner would look again
    assert np.isnan(loaded.decide(Observation(rgb=rgb, depth_m=np.ones((128, 128)), time_s=0.0)).keypoints_uv).all()
    with pytest.raises(ValueError, match="channels"):
        Policy(TransporterPickNet(TransporterConfig(channels=2, width=0.125)), loaded.steps, loaded.next_step, 6,
               (128, 128))


def test_order_decision_replaces_the_class_and_keeps_the_pixels() -> None:
    from hsim.loop.decisions import order_decision
    from perception.policies.policy import Decision

    task = load(NUT_SCENE).task
    uv = np.arange(12, dtype=float).reshape(6, 2)
    probs = np.array([0.1, 0.1, 0.7, 0.05, 0.05])
    d = Decision(subtask=2, subtask_name="pick_RoundNut", keypoints_uv=uv, keypoint_confidence=np.ones(6),
                 confidence=0.7, class_probs=probs, heatmap=np.ones((4, 4)))
    o = order_decision(d, task, None, ())
    assert o.subtask_name == "pick_SquareNut" and o.confidence == 1.0 and o.heatmap is None
    np.testing.assert_array_equal(o.keypoints_uv, uv)
    same = order_decision(d, task, None, ("SquareNut",))
    assert same.subtask == 2 and same.heatmap is not None and same.confidence == 1.0
    assert order_decision(d, task, None, ("SquareNut", "RoundNut")).done
    assert order_decision(d, task, "RoundNut", ("SquareNut",)).subtask_name == "place_RoundNut_peg2"
