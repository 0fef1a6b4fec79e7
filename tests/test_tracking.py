"""Computed-torque tracking: bounded error, torques inside ctrlrange, the step hook's contract."""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np
import pytest

from controllers import (
    InvalidConfig,
    IKSolver,
    RobotConfig,
    RobotIO,
    Tracker,
    TrackingAborted,
    TrackingConfig,
    TrajectoryConfig,
    bind,
    plan,
)
from controllers.tracking import computed_torque


@pytest.fixture()
def setup(nut_scene):
    robot = bind(RobotConfig.from_mapping(dataclasses.asdict(nut_scene.task.robot)), nut_scene.model)
    data = mujoco.MjData(nut_scene.model)
    nut_scene.reset(data, 0)
    return robot, data


def _free_space_goals(robot, n, seed):
    """Configurations near the initial one with the hand well above the table and objects."""
    ik = IKSolver(robot)
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < n:
        q = np.clip(robot.init_qpos + rng.uniform(-0.5, 0.5, robot.n_arm), robot.arm_q_min_rad + 0.1,
                    robot.arm_q_max_rad - 0.1)
        p, _R = ik.forward(q)
        if p[2] > 1.0:
            out.append(q)
    return out


def test_tracking_error_bound_and_torque_limits(setup):
    robot, data = setup
    tracker = Tracker(robot)
    cfg = TrajectoryConfig(rate_hz=tracker.config.rate_hz)
    ctrl_seen = []

    def hook(_io):
        ctrl_seen.append(data.ctrl[robot.arm_actuator_ids].copy())

    for q_goal in _free_space_goals(robot, 4, seed=0):
        traj = plan(RobotIO(robot, data).arm_q_rad(), q_goal, cfg)
        res = tracker.track(RobotIO(robot, data), traj, robot.open_ctrl, hook)
        assert res.max_error_rad < 0.01          # ~0.6 deg on any joint while moving
        assert res.settled and res.final_error_rad < tracker.config.settle_tol_rad
        assert res.min_limit_margin_rad > 0
        assert res.clipped_steps == 0 and res.max_torque_ratio <= 1.0
        assert np.all(np.isfinite(data.qpos))
    ctrl = np.array(ctrl_seen)
    assert np.all(ctrl >= robot.arm_ctrl_min - 1e-9) and np.all(ctrl <= robot.arm_ctrl_max + 1e-9)


def test_hook_called_every_control_step_and_can_abort(setup):
    robot, data = setup
    tracker = Tracker(robot)
    assert tracker.config.rate_hz >= 50.0  # hsim logs from the hook at >= 50 Hz
    (q_goal,) = _free_space_goals(robot, 1, seed=1)
    traj = plan(RobotIO(robot, data).arm_q_rad(), q_goal, TrajectoryConfig(rate_hz=tracker.config.rate_hz))
    times = []
    res = tracker.track(RobotIO(robot, data), traj, robot.open_ctrl, lambda io: times.append(io.time_s))
    assert len(times) == res.control_steps
    np.testing.assert_allclose(np.diff(times), 1.0 / tracker.config.rate_hz, atol=1e-9)

    calls = []

    def stop_after_10(io):
        calls.append(io.time_s)
        return len(calls) < 10

    traj = plan(RobotIO(robot, data).arm_q_rad(), robot.init_qpos, TrajectoryConfig(rate_hz=tracker.config.rate_hz))
    with pytest.raises(TrackingAborted, match="step hook"):
        tracker.track(RobotIO(robot, data), traj, robot.open_ctrl, stop_after_10)
    assert len(calls) == 10


def test_gripper_command_is_held(setup):
    robot, data = setup
    tracker = Tracker(robot)
    tracker.hold(RobotIO(robot, data), RobotIO(robot, data).arm_q_rad(), 0.5, robot.closed_ctrl)
    np.testing.assert_allclose(data.ctrl[robot.gripper_actuator_ids], robot.closed_ctrl)
    assert np.sum(np.abs(data.qpos[robot.gripper_qpos_adr])) < 0.005


def test_computed_torque_is_inverse_dynamics():
    M = np.array([[2.0, 0.1], [0.1, 1.0]])
    bias = np.array([0.5, -0.2])
    q = np.array([0.1, 0.2])
    tau = computed_torque(M, bias, q, np.zeros(2), q, np.zeros(2), np.array([1.0, -1.0]),
                          TrackingConfig(natural_freq_rad_s=10.0, damping_ratio=1.0))
    np.testing.assert_allclose(tau, M @ [1.0, -1.0] + bias)


def test_rate_must_divide_physics_rate(setup):
    robot, _ = setup
    with pytest.raises(InvalidConfig, match="divide"):
        Tracker(robot, TrackingConfig(rate_hz=300.0))
    with pytest.raises(InvalidConfig, match="natural_freq"):
        TrackingConfig(natural_freq_rad_s=0.0)
