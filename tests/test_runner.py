"""The closed loop with the oracle: seeded episodes, summary.json, MCAP logs, failures, interrupts."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from dataclasses import replace

import numpy as np
import pytest

from hsim.failures import FailureKind
from hsim.tools.inspect_log import success_from_log
from hsim.log.reader import read_episode
from hsim.loop import Episode, Resources, RunConfig, run_episode, run_episodes
from perception.policies.policy import Decision

from .conftest import NUT_SCENE, REPO


@pytest.fixture(scope="module")
def oracle_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("oracle_run")
    config = RunConfig(scene=NUT_SCENE, perception="oracle", episodes=3, seed=0, out_dir=out)
    return config, run_episodes(config, progress=False)


@pytest.mark.slow
def test_oracle_solves_seeded_episodes(oracle_run) -> None:
    _config, summary = oracle_run
    assert summary["episodes"] == 3 and [e["seed"] for e in summary["episodes_list"]] == [0, 1, 2]
    assert summary["successes"] == 3, [e["failure"] for e in summary["episodes_list"]]
    assert summary["max_ik_pos_err_mm"] <= 2.0 and summary["max_ik_rot_err_deg"] <= 1.0
    assert summary["max_joint_limit_violation_rad"] <= 0.0 and not summary["any_nan"]
    for key in ("scene", "perception", "episodes", "successes", "success_rate", "episodes_list"):
        assert key in summary
    for e in summary["episodes_list"]:
        assert set(e) >= {"seed", "success", "wall_s", "sim_s", "mcap", "failure", "failure_kind"}
        assert e["failure_kind"] is None and e["failure"] is None
    assert summary["failures_by_kind"] == {}


@pytest.mark.slow
def test_log_recomputes_success_and_final_state(oracle_run) -> None:
    config, summary = oracle_run
    from hsim.scene import load

    scene = load(NUT_SCENE)
    on_disk = json.loads((config.out_dir / "summary.json").read_text())
    assert on_disk["successes"] == summary["successes"]
    for entry in summary["episodes_list"]:
        log = read_episode(entry["mcap"])
        assert log.outcome.success == entry["success"] and log.outcome.interrupted is False
        assert log.outcome.failure_kind is None
        recomputed = success_from_log(log, scene.task)
        assert recomputed is not None and recomputed["success"] == entry["success"]
        assert log.decisions and log.decisions[0].message.sub_task == scene.task.subtasks[0].name


@pytest.mark.slow
def test_final_tf_equals_simulator_state(tmp_path) -> None:
    """Run one episode by hand, keep its final MjData, compare with the last /tf."""
    config = RunConfig(scene=NUT_SCENE, perception="oracle", episodes=1, seed=5, out_dir=tmp_path, log_process=False)
    captured = {}

    def factory(ep: Episode):
        captured["ep"] = ep
        from hsim.policies.oracle import OraclePolicy

        return OraclePolicy(ep.scene, ep.data, ep.camera)

    with Resources(config) as res:
        entry = run_episode(config, 5, res, policy_for=factory)
    ep = captured["ep"]
    poses = read_episode(entry["mcap"]).final_poses()
    for obj in ep.task.objects:
        bid = ep.scene.body_id(obj.body)
        np.testing.assert_allclose(poses[obj.body].pos_m, ep.data.xpos[bid], atol=1e-6)
        np.testing.assert_allclose(poses[obj.body].quat_wxyz, ep.data.xquat[bid], atol=1e-6)


@pytest.mark.slow
def test_workers_match_serial(tmp_path) -> None:
    serial = run_episodes(RunConfig(scene=NUT_SCENE, perception="oracle", episodes=2, seed=3,
                                    out_dir=tmp_path / "a", log=False), progress=False)
    parallel = run_episodes(RunConfig(scene=NUT_SCENE, perception="oracle", episodes=2, seed=3,
                                      out_dir=tmp_path / "b", log=False, workers=2), progress=False)
    for a, b in zip(serial["episodes_list"], parallel["episodes_list"]):
        assert (a["seed"], a["success"], a["sim_s"], a["failure_kind"]) == \
            (b["seed"], b["success"], b["sim_s"], b["failure_kind"])


class _NonsensePolicy:
    """Points every keypoint at one pixel of the floor behind the table: targets below the table, out of reach."""

    name = "nonsense"

    def __init__(self, task, pixel_uv):
        self.task, self.pixel_uv = task, pixel_uv

    def decide(self, observation):
        k = len(self.task.keypoints)
        return Decision(subtask=0, subtask_name=self.task.subtasks[0].name,
                        keypoints_uv=np.tile(np.asarray(self.pixel_uv, float), (k, 1)),
                        keypoint_confidence=np.ones(k), confidence=1.0)


@pytest.mark.parametrize("pixel_uv", [(0.0, 0.0), (127.0, 2.0)])  # the floor behind the table
def test_nonsense_target_is_a_recorded_failure(tmp_path, pixel_uv) -> None:
    config = RunConfig(scene=NUT_SCENE, perception="oracle", episodes=1, seed=0, out_dir=tmp_path, log=False)
    with Resources(config) as res:
        entry = run_episode(config, 0, res, policy_for=lambda ep: _NonsensePolicy(ep.task, pixel_uv))
    assert entry["success"] is False
    # the failure says what went wrong and why: the keypoints were off (diagnosed against ground truth)
    assert entry["failure_kind"] == FailureKind.KEYPOINT_OFF.value, entry["failure"]


def test_invalid_depth_makes_the_runner_look_again(tmp_path) -> None:
    config = RunConfig(scene=NUT_SCENE, perception="oracle", episodes=1, seed=0, out_dir=tmp_path, log=False,
                       max_looks=2)
    with Resources(config) as res:
        entry = run_episode(config, 0, res, policy_for=lambda ep: _NonsensePolicy(ep.task, (np.nan, 5.0)))
    assert entry["failure_kind"] == FailureKind.UNSURE_PERCEPTION.value, entry["failure"]
    assert entry["stats"]["decisions"] == 2


def test_run_config_validates() -> None:
    from hsim.errors import InvalidConfig

    with pytest.raises(InvalidConfig, match="perception"):
        RunConfig(scene=NUT_SCENE, perception="magic")
    with pytest.raises(InvalidConfig, match="episodes"):
        RunConfig(scene=NUT_SCENE, episodes=0)


@pytest.mark.slow
def test_sigint_during_third_episode_keeps_finished_ones(tmp_path, medium_scene) -> None:
    out = tmp_path / "run"
    proc = subprocess.Popen(
        [sys.executable, "-m", "hsim", "run", str(medium_scene), "--perception", "oracle", "--episodes", "5",
         "--seed", "0", "--out", str(out), "--json"],
        cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 600
    summary_path = out / "summary.json"
    while time.time() < deadline and proc.poll() is None:
        if summary_path.exists() and json.loads(summary_path.read_text())["episodes"] >= 2 \
                and (out / "episode_2.mcap").exists():
            break
        time.sleep(0.05)
    assert proc.poll() is None, "the run ended before it could be interrupted"
    time.sleep(0.3)  # into episode 3 (of ~1 s)
    proc.send_signal(signal.SIGINT)
    _stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode != 0 and "Traceback" not in stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["interrupted"] is True and [e["seed"] for e in summary["episodes_list"]] == [0, 1]
    for seed in (0, 1):
        assert read_episode(out / f"episode_{seed}.mcap").outcome.interrupted is False
    third = read_episode(out / "episode_2.mcap")
    assert third.outcome.interrupted is True and third.outcome.failure_kind is FailureKind.INTERRUPTED


def test_grasp_gating_picks_the_most_probable_possible_subtask() -> None:
    from hsim.loop.decisions import gate_decision
    from hsim.scene import load

    task = load(NUT_SCENE).task
    probs = np.array([0.6, 0.3, 0.05, 0.03, 0.02])  # pick_SquareNut, place_SquareNut, pick_RoundNut, place_RoundNut, done
    d = Decision(subtask=0, subtask_name="pick_SquareNut", keypoints_uv=np.zeros((6, 2)),
                 keypoint_confidence=np.ones(6), confidence=0.6, class_probs=probs)
    held = gate_decision(d, task, "SquareNut")
    assert held.subtask_name == "place_SquareNut_peg1" and held.confidence == pytest.approx(1.0)
    assert gate_decision(d, task, None) is d  # already possible: unchanged
    done = Decision(subtask=None, subtask_name="done", keypoints_uv=np.zeros((6, 2)), keypoint_confidence=np.ones(6),
                    confidence=0.6, class_probs=np.array([0.1, 0.1, 0.1, 0.1, 0.6]))
    assert gate_decision(done, task, "RoundNut").subtask_name == "place_RoundNut_peg2"
    # "done" only once the record has every object placed: before, the most probable pick
    too_soon = replace(done, class_probs=np.array([0.05, 0.1, 0.15, 0.1, 0.6]))
    early = gate_decision(too_soon, task, None, ("SquareNut",))
    assert early.subtask_name == "pick_RoundNut" and early.confidence == pytest.approx(0.75)
    assert gate_decision(too_soon, task, None, ("SquareNut", "RoundNut")) is too_soon
    oracle_like = Decision(subtask=1, subtask_name="place_SquareNut_peg1", keypoints_uv=np.zeros((6, 2)),
                           keypoint_confidence=np.ones(6), confidence=1.0)
    assert gate_decision(oracle_like, task, None) is oracle_like
