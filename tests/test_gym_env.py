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


def test_random_decisions_end_as_failures_never_exceptions() -> None:
    """Random actions (a random sub-task, or the right sub-task at random pixels) end in a typed failure."""
    env = gym.make(NUT_ID)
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
                    ended.append((reward, info))
                    break
    finally:
        env.close()
    assert len(ended) == 4
    for reward, info in ended:
        assert reward == 0.0 and not info["success"]
        assert FailureKind(info["failure_kind"]) and info["failure"]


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

    seeds = [10000, 10001]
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
