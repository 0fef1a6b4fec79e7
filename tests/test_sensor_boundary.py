"""The sensor boundary: while an episode runs, the actions and controllers know only the robot's own senses.

The seal below stands in for the simulation state behind :class:`controllers.RobotIO`: it passes what a
robot's encoders, motors and wrist sensor read, and raises :class:`controllers.TruthUnavailable` on any
object pose or the contact list. SEA Net episodes run through it unchanged; a contact read slipped into
the grasp check is caught; a pick sent to the other nut is noticed by the camera and undone.
"""

from __future__ import annotations

import numpy as np
import pytest

import controllers.primitives as primitives_module
import hsim.loop.episode as episode_module
from controllers import RobotIO, TruthUnavailable
from hsim.loop import RunConfig
from hsim.loop.episode import Episode, Resources

from .conftest import NUT_SCENE

#: The simulation fields a robot reads through its own sensors and actuators (robot rows only where an
#: array also holds the objects' state).
ROBOT_ROWS = {"qpos": "qpos", "qvel": "dof", "qM": None, "qfrc_bias": "dof", "qfrc_passive": "dof",
              "site_xpos": "site", "site_xmat": "site"}
PASSED = {"time", "ctrl", "actuator_force", "sensordata"}


class TruthSeal:
    """The simulation state as the robot may see it: anything else raises :class:`TruthUnavailable`."""

    def __init__(self, data, robot) -> None:
        object.__setattr__(self, "_data", data)
        rows = {"qpos": np.concatenate([robot.arm_qpos_adr, robot.gripper_qpos_adr]),
                "dof": robot.arm_dof_adr, "site": np.array([robot.grip_site_id])}
        object.__setattr__(self, "_rows", rows)

    def __getattr__(self, name: str):
        data = object.__getattribute__(self, "_data")
        if name in PASSED:
            return getattr(data, name)
        if name in ROBOT_ROWS:
            full = np.asarray(getattr(data, name))
            kind = ROBOT_ROWS[name]
            if kind is None:  # the mass matrix: the arm's block is what the robot's model gives
                return full.copy()
            out = np.full_like(full, np.nan)
            idx = self._rows[kind]
            out[idx] = full[idx]
            out.setflags(write=False)
            return out
        raise TruthUnavailable(f"the sealed state has no {name!r} for the robot")


class SealedRobotIO(RobotIO):
    __slots__ = ()

    def __init__(self, robot, data) -> None:
        super().__init__(robot, data)
        self._state = TruthSeal(data, robot)


@pytest.fixture
def sealed(monkeypatch):
    monkeypatch.setattr(episode_module, "RobotIO", SealedRobotIO)


def _episode(perception: str, seed: int, tmp_path, resources=None):
    config = RunConfig(scene=NUT_SCENE, perception=perception, episodes=1, seed=seed, out_dir=tmp_path, log=False,
                       workers=1)
    resources = resources or Resources(config)
    ep = Episode(config, resources, seed)
    return config, resources, ep


def test_robot_io_names_what_it_does_not_sense(nut_scene) -> None:
    import mujoco

    from controllers import bind

    robot = bind(nut_scene.task.robot, nut_scene.model)
    data = mujoco.MjData(nut_scene.model)
    nut_scene.reset(data, 0)
    io = RobotIO(robot, data)
    for name in ("contact", "ncon", "xpos", "data"):
        with pytest.raises(TruthUnavailable, match=name):
            getattr(io, name)
    assert io.has_wrist_sensor
    np.testing.assert_array_equal(io.arm_q_rad(), data.qpos[robot.arm_qpos_adr])
    # a command is what the motors are told; the effort is what they apply after a step (the same, unclipped)
    tau = np.linspace(-1.0, 1.0, robot.n_arm)
    io.command(tau, robot.open_ctrl)
    np.testing.assert_array_equal(io.arm_command_Nm(), tau)
    assert io.step(1)
    np.testing.assert_allclose(io.arm_effort_Nm(), tau, atol=1e-9)
    assert io.wrist_force_N().shape == (3,) and np.linalg.norm(io.wrist_force_N()) > 0  # the hand's weight
    # the seal keeps the robot's rows and hides the objects' (free joints' qpos)
    seal = TruthSeal(data, robot)
    q = seal.qpos
    assert np.all(np.isnan(np.delete(q, np.concatenate([robot.arm_qpos_adr, robot.gripper_qpos_adr]))))
    with pytest.raises(TruthUnavailable):
        seal.contact  # noqa: B018


@pytest.mark.slow
@pytest.mark.parametrize("seed", [10000, 10003])
def test_seanet_episodes_run_with_object_poses_and_contacts_sealed_off(sealed, tmp_path, seed) -> None:
    _config, resources, ep = _episode("seanet", seed, tmp_path)
    assert isinstance(ep.io, SealedRobotIO)
    with resources:
        failure = ep.run(resources.policy.for_episode(ep))
    assert failure is None, failure
    assert ep.stats.wrong_object == 0


@pytest.mark.slow
def test_a_contact_read_slipped_into_the_grasp_check_is_caught(sealed, monkeypatch, tmp_path) -> None:
    real = primitives_module.check_grasp

    def leaky(io, config=None):
        _ = io._state.contact  # what the grasp check used to do: ask MuJoCo which body the fingers touch
        return real(io, config)

    monkeypatch.setattr(primitives_module, "check_grasp", leaky)
    _config, resources, ep = _episode("seanet", 10000, tmp_path)
    with resources, pytest.raises(TruthUnavailable, match="contact"):
        ep.run(resources.policy.for_episode(ep))


@pytest.mark.slow
@pytest.mark.parametrize("perception, seed", [("oracle", 10000), ("oracle", 10001), ("seanet", 10000)])
def test_a_pick_sent_to_the_other_nut_is_seen_put_back_and_redone(tmp_path, perception, seed) -> None:
    """The probe (`benchmarks/wrong_object_probe.py`): the first pick of the square nut gets the round nut's
    keypoints. The fingers close on the round nut; the look after the lift sees its spot empty, the round nut
    goes back within 2 cm of where it stood, and the episode then succeeds."""
    import importlib.util

    from .conftest import REPO

    spec = importlib.util.spec_from_file_location("wrong_object_probe", REPO / "benchmarks" / "wrong_object_probe.py")
    probe = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(probe)
    config, resources, _ep = _episode(perception, seed, tmp_path)
    with resources:
        row = probe.probe_episode(resources, config, seed, "SquareNut", "RoundNut")
    assert row["swapped"] and row["recoveries"] == 1, row
    assert row["put_back_m"] is not None and row["put_back_m"] < 0.02, row
    assert row["success"], row


def test_the_probe_benchmark_refuses_an_unknown_perception_in_one_line() -> None:
    import subprocess
    import sys

    from .conftest import REPO

    proc = subprocess.run([sys.executable, str(REPO / "benchmarks" / "wrong_object_probe.py"), "--perception", "nope"],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2
    lines = [line for line in proc.stderr.strip().splitlines() if "WARNING" not in line]
    assert lines and "perception must be one of" in lines[-1] and "Traceback" not in proc.stderr
