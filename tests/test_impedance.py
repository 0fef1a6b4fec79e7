"""Cartesian impedance: validated config, the law's properties, a step in free space, pressing on the table
(the wrist force limit), and the hand-over to and from the joint-space tracker.

Figures these tests measure are in docs/impedance.md (``python -m pytest -q tests/test_impedance.py -s``
prints them)."""

from __future__ import annotations

import dataclasses
import math
from types import SimpleNamespace

import mujoco
import numpy as np
import pytest

from controllers import (
    CartesianImpedance,
    ImpedanceConfig,
    ImpedanceOutcome,
    InvalidConfig,
    InvalidTarget,
    RobotConfig,
    RobotIO,
    Tracker,
    TrackingAborted,
    TrajectoryConfig,
    WristSensorMissing,
    bind,
    hand_over_to_tracker,
    plan,
)
from controllers import impedance_law as law

#: The hand straight down, fingers closing along world y.
R_DOWN = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
PRESS_XY = np.array([-0.02, 0.0])


@pytest.fixture()
def setup(nut_scene):
    robot = bind(RobotConfig.from_mapping(dataclasses.asdict(nut_scene.task.robot)), nut_scene.model)
    data = mujoco.MjData(nut_scene.model)
    nut_scene.reset(data, 0)
    return robot, data, RobotIO(robot, data)


def _reversals(x: np.ndarray, hysteresis: float) -> int:
    """How often ``x`` turns (rises then falls, or back) by more than ``hysteresis``: a chatter count."""
    turns, direction, ref = 0, 0, float(x[0])
    for v in map(float, x[1:]):
        if direction == 0 and abs(v - ref) > hysteresis:
            direction, ref = (1 if v > ref else -1), v
        elif direction and (v - ref) * direction > 0:
            ref = v  # further the same way
        elif direction and abs(v - ref) > hysteresis:
            turns, direction, ref = turns + 1, -direction, v
    return turns


def test_the_chatter_count_counts_turns_beyond_the_hysteresis():
    assert _reversals(np.array([0, 1, 2, 3, 2, 1, 2, 3, 3.1, 3.0]), 0.5) == 2
    assert _reversals(np.sin(np.linspace(0, 6 * np.pi, 300)), 0.1) == 6
    assert _reversals(np.linspace(0, 1, 50) + 0.01 * np.sin(np.arange(50) * 3), 0.1) == 0


# -- config ------------------------------------------------------------------------------------


@pytest.mark.parametrize("field, value", [
    ("rate_hz", 0.0), ("stiffness_N_m", (100.0, -1.0, 100.0)), ("stiffness_N_m", (1.0, 2.0)),
    ("stiffness_Nm_rad", "stiff"), ("damping_ratio", math.nan), ("damping", (1.0,) * 5),
    ("nullspace_stiffness_Nm_rad", -1.0), ("force_limit_N", 0.0), ("torque_limit_Nm", -2.0),
    ("at_limit", "retreat"), ("back_off_m", 0.0), ("release_ratio", 1.5), ("settle_max_s", math.inf),
    ("settle_tol_m", -1e-3),
])
def test_a_bad_config_value_is_one_clear_line(field, value):
    with pytest.raises(InvalidConfig) as err:
        ImpedanceConfig(**{field: value})
    message = str(err.value)
    assert "\n" not in message and f"ImpedanceConfig.{field}" in message and repr(value)[:6] in message


def test_config_normalises_and_the_rate_must_divide_physics(setup):
    cfg = ImpedanceConfig(stiffness_N_m=500, damping_ratio=0.7, at_limit="back_off", force_limit_N=math.inf)
    assert cfg.stiffness_N_m == (500.0,) * 3 and cfg.damping_ratio == (0.7,) * 6 and cfg.at_limit.value == "back_off"
    robot, _, _ = setup
    with pytest.raises(InvalidConfig, match="divide"):
        CartesianImpedance(robot, ImpedanceConfig(rate_hz=300.0))


# -- the law's maths ---------------------------------------------------------------------------


def test_rotation_log_and_exp_are_inverse():
    rng = np.random.default_rng(0)
    for angle in [0.0, 1e-8, 1e-3, 0.5, 2.0, math.pi - 1e-3, math.pi - 1e-6]:
        axis = rng.normal(size=3)
        r = angle * axis / np.linalg.norm(axis)
        R = law.so3_exp(r)
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
        np.testing.assert_allclose(law.so3_exp(law.so3_log(R)), R, atol=1e-6)


def test_pose_error_is_in_the_grip_frame():
    R = law.so3_exp(np.array([0.3, -0.2, 1.0]))
    p = np.array([0.1, 0.2, 1.0])
    d_grip = np.array([0.01, -0.02, 0.03])
    r_grip = np.array([0.0, 0.05, -0.02])
    e = law.pose_error_grip(p, R, p + R @ d_grip, R @ law.so3_exp(r_grip))
    np.testing.assert_allclose(e, np.concatenate([d_grip, r_grip]), atol=1e-12)


def test_damping_is_critical_on_a_decoupled_axis_and_the_null_space_does_not_move_the_hand():
    rng = np.random.default_rng(1)
    lam = np.diag([3.0, 5.0, 8.0, 0.1, 0.2, 0.3])
    D = law.damping_matrix(np.full(6, 400.0), np.full(6, 1.0), np.sqrt(lam))
    np.testing.assert_allclose(np.diag(D), 2.0 * np.sqrt(400.0 * np.diag(lam)))
    A = rng.normal(size=(7, 7))
    M = A @ A.T + 7 * np.eye(7)
    J = rng.normal(size=(6, 7))
    lam, _sqrt, M_inv = law.cartesian_inertia(J, M)
    N_T = law.nullspace_projector_T(J, lam, M_inv)
    tau0 = rng.normal(size=7)
    np.testing.assert_allclose(J @ M_inv @ (N_T @ tau0), 0.0, atol=1e-10)  # no hand acceleration
    np.testing.assert_allclose(lam, np.linalg.inv(J @ M_inv @ J.T), rtol=1e-8)
    s, ds, dds = law.min_jerk(0.0)
    assert (s, ds, dds) == (0.0, 0.0, 0.0) and law.min_jerk(1.0)[0] == pytest.approx(1.0)


def test_the_wrist_reads_the_hands_weight_at_rest_and_the_controller_removes_it(setup):
    """At rest the sensor reads minus the hand's weight (~5.1 N, 0.52 kg) in its frame; less the weight the
    external wrench is ~0 in any orientation."""
    robot, data, io = setup
    imp = CartesianImpedance(robot)
    tracker = Tracker(robot)
    for dq in ([0, 0, 0, 0, 0, 0, 0], [0.3, 0.2, -0.4, 0.3, 0.8, -0.5, 1.0]):
        q = robot.init_qpos + np.array(dq)
        tracker.track(io, plan(io.arm_q_rad(), q, TrajectoryConfig(rate_hz=tracker.config.rate_hz)), robot.open_ctrl)
        tracker.hold(io, q, 0.3, robot.open_ctrl)
        assert np.linalg.norm(io.wrist_force_N()) == pytest.approx(0.52 * 9.81, rel=0.02)
        f, t = imp.external_wrench(io)
        assert np.linalg.norm(f) < 0.05 and np.linalg.norm(t) < 0.01, (f, t)


# -- free space ----------------------------------------------------------------------------------


@pytest.mark.parametrize("axis", [0, 2])
def test_a_5cm_step_settles_without_overshoot_or_chatter(setup, axis):
    robot, data, io = setup
    imp = CartesianImpedance(robot)
    p0, R0 = imp.grip_pose(io)
    goal = p0.copy()
    goal[axis] += 0.05
    trace = []
    res = imp.move_to(io, goal, R0, robot.open_ctrl, 0.0,
                      hook=lambda io_: trace.append((io_.time_s, *imp.grip_pose(io_)[0])))
    tr = np.array(trace)
    t, progress = tr[:, 0] - tr[0, 0] + imp.dt_s, (tr[:, 1 + axis] - p0[axis]) / 0.05
    t_settle = t[np.argmax(np.abs(progress - 1.0) < 0.02)]  # first time within 1 mm (2 %)
    overshoot = float(progress.max() - 1.0)
    v = np.diff(tr[:, 1 + axis]) / imp.dt_s
    after = v[np.argmax(progress > 0.9):]
    print(f"\nstep axis {axis}: settled (2%) {t_settle:.2f} s, overshoot {100 * overshoot:.2f} %, "
          f"velocity reversals after 90 %: {_reversals(after, 1e-3)}, steps {res.control_steps}, wrist reads {res.max_force_N:.2f} N, {res.max_torque_Nm:.2f} N m")
    assert res.outcome is ImpedanceOutcome.REACHED and res.final_pos_error_m < imp.config.settle_tol_m
    assert np.all(np.abs(progress - 1.0)[t > t_settle] < 0.02)
    assert t_settle < 1.2 and res.sim_s < 1.6
    assert overshoot < 0.02  # < 1 mm
    assert _reversals(after, 1e-3) <= 1  # no ringing: at most one turn of more than 1 mm/s once 90 % there
    assert res.final_rot_error_rad < imp.config.settle_tol_rad and res.max_force_N < imp.config.force_limit_N


# -- contact with the table ---------------------------------------------------------------------


@pytest.mark.parametrize("action", ["stop", "back_off"])
def test_pressing_2cm_into_the_table_stops_at_the_force_limit_without_chatter(setup, nut_scene, action):
    """From 1.5 cm above the table (grip site; the fingertips touch at ~9 mm), a set point 2 cm below its
    surface over 8 s (contact at ~6 mm/s): the wrist force stays within 1 N of the 25 N limit, the motion ends as configured, and the
    force trace turns at most 4 times by more than 1 N (impact peak, relief, the spring's ramp, the release;
    the back-off's own motion reads up to ~0.8 N of the hand's uncompensated inertia)."""
    robot, data, io = setup
    for body in range(nut_scene.model.nbody):  # the press point is clear of every free body
        if nut_scene.model.body_jntnum[body] and nut_scene.model.jnt_type[
                nut_scene.model.body_jntadr[body]] == mujoco.mjtJoint.mjJNT_FREE:
            assert np.linalg.norm(data.xpos[body][:2] - PRESS_XY) > 0.1
    cfg = ImpedanceConfig(at_limit=action)
    imp = CartesianImpedance(robot, cfg)
    top = nut_scene.task.table_top_z_m
    approach = imp.move_to(io, np.r_[PRESS_XY, top + 0.015], R_DOWN, robot.open_ctrl, 1.0)
    assert approach.outcome is ImpedanceOutcome.REACHED and approach.max_force_N < 2.0
    forces, heights = [], []

    def hook(io_):
        forces.append(float(np.linalg.norm(imp.external_wrench(io_)[0])))
        heights.append(imp.grip_pose(io_)[0][2])

    res = imp.move_to(io, np.r_[PRESS_XY, top - 0.02], R_DOWN, robot.open_ctrl, 8.0, hook)
    forces, heights = np.array(forces), np.array(heights)
    contact = int(np.argmax(forces > 1.0))
    print(f"\npress ({action}): peak {forces.max():.2f} N (limit {cfg.force_limit_N}), impact peak "
          f"{forces[contact:contact + 25].max():.2f} N, limit passed {res.limit_time_s:.3f} s, force turns "
          f"{_reversals(forces[contact:], 1.0)}, end force {res.final_force_N:.2f} N, grip above table at contact "
          f"{1e3 * (heights[contact] - top):.1f} mm, at end {1e3 * (heights[-1] - top):.1f} mm")
    assert res.outcome is (ImpedanceOutcome.STOPPED if action == "stop" else ImpedanceOutcome.BACKED_OFF)
    assert res.limit_time_s is not None and forces.max() == pytest.approx(res.max_force_N)
    assert res.max_force_N <= cfg.force_limit_N + 1.0 and res.max_torque_Nm < cfg.torque_limit_Nm
    assert _reversals(forces[contact:], 1.0) <= 4
    assert res.final_force_N <= cfg.release_ratio * cfg.force_limit_N
    assert np.all(np.isfinite(data.qpos)) and res.clipped_steps == 0
    if action == "back_off":
        assert res.final_force_N < 0.5 and heights[-1] - heights[contact] == pytest.approx(cfg.back_off_m, abs=3e-3)
    else:
        assert abs(heights[-1] - heights[contact]) < 2e-3  # held where it touched


# -- hand-over -------------------------------------------------------------------------------------


def test_hand_over_to_the_tracker_and_back_has_no_torque_jump_or_velocity_spike(setup):
    robot, data, io = setup
    imp, tracker = CartesianImpedance(robot), Tracker(robot)
    log = []

    def hook(io_):
        log.append((io_.arm_command_Nm(), io_.arm_qd_rad_s()))

    p, R = imp.grip_pose(io)
    assert imp.move_to(io, p + [0.03, 0.02, -0.05], R, robot.open_ctrl, 1.0, hook).outcome is ImpedanceOutcome.REACHED
    n = len(log)
    hand_over_to_tracker(io, tracker, robot.open_ctrl, hook)
    tau, qd = np.array([e[0] for e in log]), np.array([e[1] for e in log])
    jump = float(np.max(np.abs(tau[n] - tau[n - 1])))
    own = float(np.max(np.abs(np.diff(tau[n - 50:n], axis=0))))
    print(f"\nimpedance -> tracker: torque jump {jump:.3f} N m (impedance's own step changes {own:.3f}), "
          f"max |qd| after {np.abs(qd[n:]).max():.4f} rad/s")
    assert jump < 0.5 and np.abs(qd[n:]).max() <= max(1.5 * np.abs(qd[n - 1]).max(), 0.01)

    q_goal = io.arm_q_rad() + np.array([0.2, -0.1, 0.1, 0.15, 0.0, -0.1, 0.2])
    tracker.track(io, plan(io.arm_q_rad(), q_goal, TrajectoryConfig(rate_hz=tracker.config.rate_hz)),
                  robot.open_ctrl, hook)
    n = len(log)
    res = imp.hold(io, 0.3, robot.open_ctrl, hook)
    tau, qd = np.array([e[0] for e in log]), np.array([e[1] for e in log])
    jump = float(np.max(np.abs(tau[n] - tau[n - 1])))
    own = float(np.max(np.abs(np.diff(tau[n - 20:n], axis=0))))
    print(f"tracker -> impedance: torque jump {jump:.3f} N m (tracker's own step changes {own:.3f}), "
          f"max |qd| after {np.abs(qd[n:]).max():.4f} rad/s, hand moved {1e3 * res.final_pos_error_m:.2f} mm")
    assert jump < 3.0 and jump <= own  # no more than the tracker's own feedback changes from step to step
    assert np.abs(qd[n:]).max() < 0.02 and res.final_pos_error_m < 1e-3


# -- errors ------------------------------------------------------------------------------------------


def test_bad_targets_a_missing_sensor_and_the_hook_raise_controller_errors(setup):
    robot, data, io = setup
    imp = CartesianImpedance(robot)
    p, R = imp.grip_pose(io)
    with pytest.raises(InvalidTarget, match="position"):
        imp.move_to(io, [np.nan, 0, 1], R, robot.open_ctrl)
    with pytest.raises(InvalidTarget, match="rotation"):
        imp.move_to(io, p, 2 * R, robot.open_ctrl)
    with pytest.raises(InvalidTarget, match="duration"):
        imp.move_to(io, p, R, robot.open_ctrl, -1.0)
    with pytest.raises(WristSensorMissing, match="math.inf"):
        imp.move_to(SimpleNamespace(has_wrist_sensor=False), p, R, robot.open_ctrl)
    calls = []
    with pytest.raises(TrackingAborted, match="step hook"):
        imp.move_to(io, p + [0, 0, 0.02], R, robot.open_ctrl, 1.0, lambda io_: calls.append(1) or len(calls) < 5)
    assert len(calls) == 5
