"""Joint-space computed-torque tracking of a planned trajectory at a fixed control rate.

At each control step (every ``round(1 / (rate_hz * timestep))`` physics steps)
the arm torque is

    tau = M_aa(q) (qdd_des + Kp (q_des - q) + Kd (qd_des - qd)) + bias_a(q, qd)

with ``M_aa`` the arm block of MuJoCo's joint-space inertia (``mj_fullM`` of
``qM``, armature included) and ``bias_a`` the arm entries of ``qfrc_bias``
(gravity, Coriolis, centrifugal) minus ``qfrc_passive`` (joint damping and
fluid drag), all as left by the last physics step: the robot's own dynamics
model, read through :meth:`controllers.sensors.RobotIO.arm_dynamics`. The
fluid term matters: robosuite's scenes set air density 1.2 and its Panda
fingertip bodies (0.01 kg with 0.01 kg m^2 inertia) get metre-sized
equivalent fluid boxes, ~11 N m of drag on joint 7 (limit 12 N m) at 1.3 rad/s. Torques are clipped to the actuators' ctrlrange (each clipped
control step is counted) and held for the physics steps of the control
period; the gripper's ctrl is held at the commanded value.

After every control step ``step_hook(io)`` is called, if given: the caller
logs there, and returning ``False`` aborts with :class:`TrackingAborted`
(e.g. on an episode time limit); an exception it raises propagates unchanged.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any
from dataclasses import dataclass

import numpy as np

from controllers.errors import InvalidConfig, TrackingAborted
from controllers.robot import BoundRobot
from controllers.sensors import RobotIO, StepHook
from controllers.trajectory import JointTrajectory


@dataclass(frozen=True)
class TrackingConfig:
    """Gains and rates of the computed-torque tracker.

    Attributes:
        rate_hz: control rate; must divide the physics rate (1 / timestep).
        natural_freq_rad_s: closed-loop natural frequency w of the error dynamics
            (Kp = w^2, Kd = 2 zeta w), same for every joint.
        damping_ratio: zeta.
        settle_tol_rad: after the trajectory, hold the goal until every joint error is below this ...
        settle_vel_tol_rad_s: ... and every joint speed below this ...
        settle_max_s: ... or this much simulated time has passed.
    """

    rate_hz: float = 100.0
    natural_freq_rad_s: float = 40.0
    damping_ratio: float = 1.0
    settle_tol_rad: float = 2e-3
    settle_vel_tol_rad_s: float = 0.02
    settle_max_s: float = 0.5

    def __post_init__(self) -> None:
        for name in ("rate_hz", "natural_freq_rad_s", "damping_ratio", "settle_tol_rad", "settle_vel_tol_rad_s"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise InvalidConfig(f"TrackingConfig.{name} must be a positive number, got {v!r}")
        if not (math.isfinite(self.settle_max_s) and self.settle_max_s >= 0):
            raise InvalidConfig(f"TrackingConfig.settle_max_s must be >= 0, got {self.settle_max_s!r}")

    @property
    def kp(self) -> float:
        return self.natural_freq_rad_s**2

    @property
    def kd(self) -> float:
        return 2.0 * self.damping_ratio * self.natural_freq_rad_s


@dataclass
class TrackingResult:
    """What one tracking run did.

    Attributes:
        control_steps: control steps taken (including settling).
        sim_s: simulated time spent, s.
        max_error_rad: max over time and joints of |q_des - q| while following the trajectory.
        final_error_rad: max joint |q_goal - q| at the end.
        clipped_steps: control steps in which at least one arm torque was clipped.
        max_torque_ratio: max over steps and joints of |tau_requested| / ctrl limit (> 1 means clipped).
        min_limit_margin_rad: smallest distance of any arm joint to its range (negative = outside).
        settled: the goal was reached within the settle tolerances.
    """

    control_steps: int = 0
    sim_s: float = 0.0
    max_error_rad: float = 0.0
    final_error_rad: float = 0.0
    clipped_steps: int = 0
    max_torque_ratio: float = 0.0
    min_limit_margin_rad: float = math.inf
    settled: bool = False

    def merge(self, other: TrackingResult) -> None:
        """Accumulate ``other`` (a later run) into this one."""
        self.control_steps += other.control_steps
        self.sim_s += other.sim_s
        self.max_error_rad = max(self.max_error_rad, other.max_error_rad)
        self.final_error_rad = other.final_error_rad
        self.clipped_steps += other.clipped_steps
        self.max_torque_ratio = max(self.max_torque_ratio, other.max_torque_ratio)
        self.min_limit_margin_rad = min(self.min_limit_margin_rad, other.min_limit_margin_rad)
        self.settled = other.settled


def control_substeps(rate_hz: float, timestep_s: float, config_name: str) -> tuple[int, float]:
    """(physics steps per control step, the control period in s) of a controller running at ``rate_hz``;
    InvalidConfig naming ``config_name``'s ``rate_hz`` unless it divides the physics rate."""
    ratio = 1.0 / (rate_hz * timestep_s)
    substeps = int(round(ratio))
    if substeps < 1 or abs(ratio - substeps) > 1e-6:
        raise InvalidConfig(f"{config_name}.rate_hz {rate_hz} must divide the physics rate {1.0 / timestep_s:.1f} Hz")
    return substeps, substeps * timestep_s


def torque_limit(robot: BoundRobot) -> np.ndarray:
    """(n_arm,) the largest |torque| each arm actuator applies, N m."""
    return np.maximum(np.abs(robot.arm_ctrl_min), np.abs(robot.arm_ctrl_max))


def clip_to_actuators(tau: np.ndarray, robot: BoundRobot, limit: np.ndarray, res: Any) -> np.ndarray:
    """``tau`` (n_arm,) N m clipped to the arm actuators' ctrlrange (``limit``: :func:`torque_limit`); ``res`` (a
    tracking or impedance result) books the largest |tau| / limit asked for and counts a step that needed
    clipping."""
    ratio = float(np.max(np.abs(tau) / limit))
    res.max_torque_ratio = max(res.max_torque_ratio, ratio)
    if ratio <= 1.0:
        return tau
    res.clipped_steps += 1
    return np.clip(tau, robot.arm_ctrl_min, robot.arm_ctrl_max)


def computed_torque(M_arm: np.ndarray, bias_arm: np.ndarray, q: np.ndarray, qd: np.ndarray,
                    q_des: np.ndarray, qd_des: np.ndarray, qdd_des: np.ndarray, gains: TrackingConfig) -> np.ndarray:
    """tau = M (qdd_des + kp e + kd ed) + bias, all (n,) / (n, n), SI units (rad, N m).

    ``bias`` is every velocity/position-dependent generalised force to cancel:
    ``qfrc_bias - qfrc_passive`` in MuJoCo's terms. ``gains`` gives ``kp`` (1/s^2) and ``kd`` (1/s), e.g.
    ``TrackingConfig(natural_freq_rad_s=10.0)`` for kp = 100, kd = 20.
    """
    kp, kd = gains.kp, gains.kd
    return M_arm @ (qdd_des + kp * (q_des - q) + kd * (qd_des - qd)) + bias_arm


class Tracker:
    """Drives a bound robot's torque-controlled arm along joint trajectories."""

    def __init__(self, robot: BoundRobot, config: TrackingConfig | None = None):
        self.robot = robot
        self.config = config or TrackingConfig()
        model = robot.model
        self.substeps, self.dt_s = control_substeps(self.config.rate_hz, model.opt.timestep, "TrackingConfig")
        self._M = np.zeros((model.nv, model.nv))
        self._lim = torque_limit(robot)
        self.actuation: Callable[[np.ndarray], np.ndarray] | None = None
        """The motors between command and joint (None: the commanded torques are applied): called with each
        control step's commanded torques (n_arm,), returns the torques applied in it (clipped to the range
        after). A fault model (:class:`hsim.world.faults.Actuation`) sets it for an episode."""

    # -- one control step --------------------------------------------------------------
    def _step(self, io: RobotIO, q_des: np.ndarray, qd_des: np.ndarray, qdd_des: np.ndarray,
              gripper_ctrl: np.ndarray, res: TrackingResult, hook: StepHook | None) -> np.ndarray:
        r = self.robot
        q, qd = io.arm_q_rad(), io.arm_qd_rad_s()
        M_arm, bias = io.arm_dynamics(self._M)
        tau = computed_torque(M_arm, bias, q, qd, q_des, qd_des, qdd_des, self.config)
        tau = clip_to_actuators(tau, r, self._lim, res)
        if self.actuation is not None:
            tau = np.clip(self.actuation(tau), r.arm_ctrl_min, r.arm_ctrl_max)
        io.command(tau, gripper_ctrl)
        go_on = io.step(self.substeps, hook)
        res.control_steps += 1
        res.sim_s += self.dt_s
        q = io.arm_q_rad()
        margin = float(min(np.min(q - r.arm_q_min_rad), np.min(r.arm_q_max_rad - q)))
        res.min_limit_margin_rad = min(res.min_limit_margin_rad, margin)
        if not go_on:
            raise TrackingAborted(f"step hook stopped the motion at t = {io.time_s:.3f} s")
        return q

    # -- public ------------------------------------------------------------------------
    def track(self, io: RobotIO, traj: JointTrajectory, gripper_ctrl: np.ndarray,
              hook: StepHook | None = None, settle: bool = True) -> TrackingResult:
        """Follow ``traj`` (sampled at this tracker's rate) then hold its end until settled.

        Args:
            io: the robot's sensors and actuators (the physics is stepped through it).
            traj: planned trajectory; its samples are applied one per control step.
            gripper_ctrl: (n_grip,) ctrl held on the gripper actuators.
            hook: :data:`StepHook` called after every control step.
            settle: after the last sample, hold the goal (up to ``settle_max_s``)
                until the joint error and speed are within tolerance.

        Raises:
            TrackingAborted: the hook returned False.
            SimulationDiverged: the state became non-finite.
        """
        g = np.asarray(gripper_ctrl, dtype=float)
        res = TrackingResult()
        for k in range(len(traj.t_s) - 1):
            # Feedback on the reference at the current time; the feedforward acceleration is
            # the mean over the coming control period (the torque is held over it).
            qdd_ff = 0.5 * (traj.qdd_rad_s2[k] + traj.qdd_rad_s2[k + 1])
            q = self._step(io, traj.q_rad[k], traj.qd_rad_s[k], qdd_ff, g, res, hook)
            res.max_error_rad = max(res.max_error_rad, float(np.max(np.abs(traj.q_rad[k + 1] - q))))
        res.merge(self.hold(io, traj.q_end, self.config.settle_max_s if settle else 0.0, g, hook,
                            until_settled=True))
        return res

    def hold(self, io: RobotIO, q_goal: np.ndarray, duration_s: float, gripper_ctrl: np.ndarray,
             hook: StepHook | None = None, until_settled: bool = False) -> TrackingResult:
        """Hold the arm at ``q_goal`` (n_arm,) for ``duration_s`` of simulated time (e.g. while the
        gripper moves); with ``until_settled`` stop early once error and speed are within tolerance."""
        g = np.asarray(gripper_ctrl, dtype=float)
        res = TrackingResult()
        zero = np.zeros(self.robot.n_arm)
        n = int(round(duration_s / self.dt_s))
        cfg = self.config
        for _ in range(n):
            if until_settled:
                e = float(np.max(np.abs(q_goal - io.arm_q_rad())))
                v = float(np.max(np.abs(io.arm_qd_rad_s())))
                if e <= cfg.settle_tol_rad and v <= cfg.settle_vel_tol_rad_s:
                    break
            self._step(io, q_goal, zero, zero, g, res, hook)
        q = io.arm_q_rad()
        res.final_error_rad = float(np.max(np.abs(q_goal - q)))
        v = float(np.max(np.abs(io.arm_qd_rad_s())))
        res.settled = res.final_error_rad <= cfg.settle_tol_rad and v <= cfg.settle_vel_tol_rad_s
        return res
