"""The Gymnasium environments: Gymnasium's own checker, random decisions, the oracle through the environment
against ``hsim run``, and a vector of two in subprocesses."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import hsim  # noqa: F401  (registers the ids)
from hsim.envs import env_id, task_scenes
from hsim.errors import HsimError
from hsim.failures import FailureKind

from .conftest import NUT_SCENE, REPO

NUT_ID = "hsim/NutAssembly-v0"


def test_one_id_per_task_scene() -> None:
    ids = task_scenes(REPO / "scenes")
    assert NUT_ID in ids and ids[NUT_ID] == NUT_SCENE
    assert set(ids) == {env_id(p.with_name(p.name.removesuffix(".task.json") + ".xml"))
                        for p in (REPO / "scenes").glob("*.task.json")}
    assert set(ids) <= set(gym.registry)


@pytest.mark.parametrize("eid", sorted(task_scenes(REPO / "scenes")))
def test_gymnasiums_checker_passes_without_a_warning(eid) -> None:
    env = gym.make(eid, render_mode="rgb_array")
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            check_env(env.unwrapped)
        assert not [str(w.message) for w in caught]
        env.reset(seed=10000)
        assert env.render().shape == env.observation_space["rgb"].shape
    finally:
        env.close()


def _start_state(env, obs: dict, info: dict, seed: int, decisions: int) -> None:
    """Nothing held, nothing placed, the clock at 0, ``decisions`` made, the episode not over."""
    assert obs in env.observation_space
    assert obs["held"] == 0 and obs["placed"].tolist() == [0, 0] and obs["time_s"].tolist() == [0.0]
    assert info == {"seed": seed, "sim_s": 0.0, "decisions": decisions, "success": False, "failure": None,
                    "failure_kind": None}


def test_random_decisions_end_as_failures_never_exceptions() -> None:
    """Random actions (a random sub-task, or the right sub-task at random pixels) end in a typed failure, each of
    the kind its mistake makes; deliberately wrong decisions end exactly as the loop's rules say."""
    env = gym.make(NUT_ID)
    u = env.unwrapped
    env.action_space.seed(3)
    ended = []
    try:
        for seed in range(4):
            obs, info = env.reset(seed=200 + seed)
            for _ in range(12):
                action = env.action_space.sample()
                if seed % 2:  # the sub-task the state calls for, at random pixels
                    action["subtask"] = env.unwrapped.oracle_action()["subtask"]
                obs, reward, terminated, truncated, info = env.step(action)
                assert obs in env.observation_space
                if terminated or truncated:
                    ended.append((action["subtask"], reward, terminated, truncated, info))
                    break
        assert len(ended) == 4
        for subtask, reward, terminated, truncated, info in ended:
            assert reward == 0.0 and not info["success"] and terminated and not truncated
            assert FailureKind(info["failure_kind"]) and info["failure"]
        # seeds 200 and 202 draw a place (sub-task 3) with the hand empty: refused at once as the wrong class;
        # seeds 201 and 203 act the right pick at random pixels: the diagnosis names the keypoint that was off
        assert [e[0] for e in ended[::2]] == [3, 3]
        assert [e[4]["failure_kind"] for e in ended] == [FailureKind.CLASS_WRONG.value, FailureKind.KEYPOINT_OFF.value,
                                                         FailureKind.CLASS_WRONG.value, FailureKind.KEYPOINT_OFF.value]
        for _, _, _, _, info in ended[::2]:
            assert info["decisions"] == 1 and info["sim_s"] == 0.0
            assert info["failure"] == "perception class wrong: place_RoundNut_peg2 chosen while RoundNut is not held"
        assert all(e[4]["failure"].startswith("keypoint off by ") for e in ended[1::2])

        # Deliberate mistakes at the start of seed 10000, with the oracle's pixels:
        # placing the square nut before picking it is the wrong class, and the episode ends at that decision
        _start_state(env, *env.reset(seed=10000), 10000, 0)
        good = u.oracle_action()
        assert good["subtask"] == 0
        obs, reward, terminated, truncated, info = env.step({**good, "subtask": 1})
        assert (reward, terminated, truncated) == (0.0, True, False)
        assert info["failure_kind"] == FailureKind.CLASS_WRONG.value and info["decisions"] == 1
        assert info["failure"] == "perception class wrong: place_SquareNut_peg1 chosen while SquareNut is not held"
        assert obs["held"] == 0 and obs["time_s"].tolist() == [0.0]
        # "done" with nothing placed: the success rule does not hold, diagnosed as the wrong class
        _start_state(env, *env.reset(seed=10000), 10000, 0)
        obs, reward, terminated, truncated, info = env.step({**good, "subtask": u.n_subtasks})
        assert (reward, terminated, truncated) == (0.0, True, False)
        assert info["failure_kind"] == FailureKind.CLASS_WRONG.value
        assert info["failure"].startswith("perception class wrong (should be pick_SquareNut)")
        # the right pick with its handle "not seen": the loop looks again, unmoved, and the max_looks-th unsure
        # look in a row ends the episode as unsure perception
        _start_state(env, *env.reset(seed=10000), 10000, 0)
        unseen = {"subtask": 0, "pixels": good["pixels"].copy()}
        unseen["pixels"][0] = -1.0
        for look in range(1, u.config.max_looks):
            obs, reward, terminated, truncated, info = env.step(unseen)
            assert (reward, terminated, truncated) == (0.0, False, False)
            _start_state(env, obs, info, 10000, look)
        obs, reward, terminated, truncated, info = env.step(unseen)
        assert (reward, terminated, truncated) == (0.0, True, False) and u.config.max_looks == 3
        assert info["failure_kind"] == FailureKind.UNSURE_PERCEPTION.value and info["decisions"] == 3
        assert info["failure"] == "perception: low confidence for 3 looks in a row (pick_SquareNut)"
        with pytest.raises(HsimError, match="reset"):  # the episode is over
            env.step(good)
    finally:
        env.close()


def test_a_malformed_action_is_refused_in_one_line() -> None:
    from hsim.errors import HsimError

    env = gym.make(NUT_ID).unwrapped
    try:
        with pytest.raises(HsimError, match="subtask must be in"):
            env.decision({"subtask": 99, "pixels": np.zeros((6, 2))})
        with pytest.raises(HsimError, match="an action is"):
            env.decision({"subtask": 0, "pixels": np.zeros(5)})
        with pytest.raises(HsimError, match="reset"):
            env.step(env.action_space.sample())
    finally:
        env.close()


@pytest.mark.slow
def test_the_oracle_through_the_environment_is_hsim_run(tmp_path) -> None:
    """Same seed, the oracle's decisions: the environment and `hsim run --perception oracle` end alike, at the
    same simulated time; the environment's optional log is a complete episode file with that outcome."""
    from hsim.log.reader import read_episode
    from hsim.loop import RunConfig, run_episodes

    seeds = [10001]
    summary = run_episodes(RunConfig(scene=NUT_SCENE, perception="oracle", episodes=len(seeds), seed=seeds[0],
                                     out_dir=tmp_path / "run", log=False), progress=False)
    by_seed = {e["seed"]: e for e in summary["episodes_list"]}
    env = gym.make(NUT_ID, log_dir=tmp_path / "env")
    try:
        for seed in seeds:
            obs, info = env.reset(seed=seed)
            steps, done = 0, False
            while not done:
                obs, reward, terminated, truncated, info = env.step(env.unwrapped.oracle_action())
                done = terminated or truncated
                steps += 1
            want = by_seed[seed]
            assert (info["success"], info["failure_kind"], info["sim_s"]) == \
                (want["success"], want["failure_kind"], want["sim_s"]), seed
            assert reward == float(want["success"]) and info["decisions"] == want["stats"]["decisions"] == steps
            log = read_episode(tmp_path / "env" / f"episode_{seed}.mcap", decode_images=False)
            assert log.outcome.success == want["success"] and not log.outcome.interrupted
            assert len(log.decisions) == steps
    finally:
        env.close()


@pytest.mark.slow
def test_an_async_vector_of_two_runs() -> None:
    # spawn: this process already holds GL contexts (earlier tests), which a forked child must not inherit;
    # "hsim:" makes gym.make import hsim (which registers the ids) in the fresh child
    envs = gym.vector.AsyncVectorEnv([lambda: gym.make(f"hsim:{NUT_ID}")] * 2, context="spawn")
    try:
        obs, info = envs.reset(seed=[10000, 10001])
        assert obs["rgb"].shape == (2, *envs.single_observation_space["rgb"].shape)
        assert list(info["seed"]) == [10000, 10001]
        assert not np.array_equal(obs["rgb"][0], obs["rgb"][1])  # two seeds, two scene draws
        envs.action_space.seed(0)
        for _ in range(2):
            obs, reward, terminated, truncated, info = envs.step(envs.action_space.sample())
            assert obs["depth_m"].shape[0] == 2 and reward.shape == (2,)
    finally:
        envs.close()
