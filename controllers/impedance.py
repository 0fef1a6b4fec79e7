"""Cartesian impedance control of the grip site, with a wrist force and torque limit.

At each control step (every ``round(1 / (rate_hz * timestep))`` physics steps) the arm torque is

    tau = J^T (K e + D (v_des - v)) + bias(q, qd) + N^T (k_ns (q_posture - q) - d_ns qd)

(:mod:`controllers.impedance_law`): ``e`` the pose error and ``v`` the twist of the grip site, both in the
grip frame, where the stiffness ``K`` (N/m, N m/rad) and damping ``D`` are diagonal per axis; ``bias`` the
arm's gravity, Coriolis and centrifugal torques less the passive ones, read from the arm's own model as
:mod:`controllers.tracking` does; ``N^T`` the dynamically consistent null-space projector, so the posture
spring shapes the elbow without moving the hand. Torques are clipped to the actuators' ctrlrange; the
gripper's command is held. The Jacobian and the hand's pose come from the robot's own kinematics at its
encoders (a private ``MjData`` of the robot's model, never the world's state).

The target moves from the pose at the start to the goal on a minimum-jerk profile over ``duration_s``
(0: a step), then is held until the error and the speed are within tolerance (or ``settle_max_s``).
After every control step the wrist sensor's reading, less the hand's own weight, is checked against the
force and torque limits; past one the motion ends as configured: ``stop`` holds the pose the hand is at
(the spring lets go: the force falls), ``back_off`` moves the target ``back_off_m`` along the force the
world puts on the hand (away from what it touches). Either then settles and returns.

Hand-over: an impedance motion starts from the pose the hand is at (zero spring force, the set point's
velocity zero), so it can take over from :class:`~controllers.tracking.Tracker` at any rest. The other way,
:func:`hand_over_to_tracker` plans a joint trajectory from the encoders' position *and velocity* to rest
where the arm is, so the tracker's reference starts on the state (no damping of a residual null-space
creep, which a plain ``Tracker.hold`` would answer with ``M kd qd``, ~2 N m at 5 mrad/s).
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

import mujoco
import numpy as np

import controllers.impedance_law as law
from controllers.errors import ControllerError, InvalidConfig, InvalidTarget, TrackingAborted
from controllers.robot import BoundRobot
from controllers.sensors import RobotIO, StepHook, wrist_sensor_id
from controllers.tracking import Tracker, TrackingResult, clip_to_actuators, control_substeps, torque_limit
from controllers.trajectory import TrajectoryConfig, plan


class WristSensorMissing(ControllerError):
    """A force or torque limit was asked of a robot without a wrist force-torque sensor."""


class LimitAction(str, enum.Enum):
    """What a motion does when the wrist force or torque passes its limit."""

    STOP = "stop"
    BACK_OFF = "back_off"


class ImpedanceOutcome(str, enum.Enum):
    """How an impedance motion ended."""

    REACHED = "reached"  # settled at the goal within tolerance
    STOPPED = "stopped"  # a limit was passed; the hand held where it was
    BACKED_OFF = "backed_off"  # a limit was passed; the hand moved back from the contact
    UNSETTLED = "unsettled"  # settle_max_s ran out short of the goal, no limit passed (blocked, or too soft)


def _vector(value: object, n: int, name: str, lower: float = 0.0) -> tuple[float, ...]:
    """``value`` (a number, or n numbers) as an n-tuple of finite floats >= ``lower``; else InvalidConfig."""
    try:
        out = (float(value),) * n if isinstance(value, (int, float)) else tuple(float(v) for v in value)
    except (TypeError, ValueError):
        raise InvalidConfig(f"ImpedanceConfig.{name} must be a number or {n} numbers, got {value!r}") from None
    if len(out) != n or not all(math.isfinite(v) and v >= lower for v in out):
        raise InvalidConfig(f"ImpedanceConfig.{name} must be {n} finite numbers >= {lower}, got {value!r}")
    return out


def _positive(value: object, name: str, allow_inf: bool = False) -> None:
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) and value > 0
    if not ok or (math.isinf(value) and not allow_inf) or math.isnan(value):
        raise InvalidConfig(f"ImpedanceConfig.{name} must be a positive number, got {value!r}")


@dataclass(frozen=True)
class ImpedanceConfig:
    """Gains, limits and tolerances of :class:`CartesianImpedance`. Per-axis values are in the grip frame.

    Attributes:
        rate_hz: control rate; must divide the physics rate.
        stiffness_N_m: (3,) translational stiffness along grip x, y, z, N/m (0: that axis is free).
        stiffness_Nm_rad: (3,) rotational stiffness about grip x, y, z, N m/rad.
        damping_ratio: (6,) or one number: zeta per axis, against the hand's own Cartesian inertia.
        damping: None (from ``damping_ratio``), or (6,) explicit diagonal damping, N s/m and N m s/rad.
        nullspace_stiffness_Nm_rad: joint-space posture spring, projected into the null space.
        nullspace_damping_ratio: its zeta, per joint against the joint's own inertia.
        force_limit_N / torque_limit_Nm: norm of the external wrench at the wrist sensor (the hand's weight
            compensated; torque about the sensor's site) that ends the motion; ``math.inf`` disables.
        at_limit: ``"stop"`` or ``"back_off"``.
        back_off_m: distance the target moves back along the contact force with ``back_off``.
        release_ratio: after a limit, the motion settles only once the wrench is below this fraction of
            its limits (the arm's momentum against the contact takes ~0.1 s to relax).
        settle_tol_m / settle_tol_rad: settled when the position and rotation errors are below these ...
        settle_vel_tol_m_s: ... and the hand's speed below this ...
        settle_joint_vel_tol_rad_s: ... and every joint's (the null space's creep too: a tracker that takes over
            damps what is left, ``M kd qd``) ...
        settle_max_s: ... or this much simulated time has passed after the target's motion.
    """

    rate_hz: float = 500.0
    stiffness_N_m: tuple[float, ...] = (2000.0, 2000.0, 2000.0)
    stiffness_Nm_rad: tuple[float, ...] = (150.0, 150.0, 150.0)
    damping_ratio: tuple[float, ...] | float = 1.0
    damping: tuple[float, ...] | None = None
    nullspace_stiffness_Nm_rad: float = 10.0
    nullspace_damping_ratio: float = 1.0
    force_limit_N: float = 25.0
    torque_limit_Nm: float = 5.0
    at_limit: LimitAction | str = LimitAction.STOP
    back_off_m: float = 0.01
    release_ratio: float = 0.2
    settle_tol_m: float = 1e-3
    settle_tol_rad: float = 0.01
    settle_vel_tol_m_s: float = 5e-3
    settle_joint_vel_tol_rad_s: float = 5e-3
    settle_max_s: float = 2.0

    def __post_init__(self) -> None:
        put = object.__setattr__
        put(self, "stiffness_N_m", _vector(self.stiffness_N_m, 3, "stiffness_N_m"))
        put(self, "stiffness_Nm_rad", _vector(self.stiffness_Nm_rad, 3, "stiffness_Nm_rad"))
        put(self, "damping_ratio", _vector(self.damping_ratio, 6, "damping_ratio"))
        if self.damping is not None:
            put(self, "damping", _vector(self.damping, 6, "damping"))
        if not (isinstance(self.nullspace_stiffness_Nm_rad, (int, float)) and math.isfinite(
                self.nullspace_stiffness_Nm_rad) and self.nullspace_stiffness_Nm_rad >= 0):
            raise InvalidConfig("ImpedanceConfig.nullspace_stiffness_Nm_rad must be a finite number >= 0, "
                                f"got {self.nullspace_stiffness_Nm_rad!r}")
        for name in ("rate_hz", "nullspace_damping_ratio", "back_off_m", "settle_tol_m", "settle_tol_rad",
                     "settle_vel_tol_m_s", "settle_joint_vel_tol_rad_s"):
            _positive(getattr(self, name), name)
        for name in ("force_limit_N", "torque_limit_Nm"):
            _positive(getattr(self, name), name, allow_inf=True)
        _positive(self.release_ratio, "release_ratio")
        if self.release_ratio > 1:
            raise InvalidConfig(f"ImpedanceConfig.release_ratio must be in (0, 1], got {self.release_ratio!r}")
        try:
            put(self, "at_limit", LimitAction(self.at_limit))
        except ValueError:
            raise InvalidConfig(f"ImpedanceConfig.at_limit must be 'stop' or 'back_off', got {self.at_limit!r}") from None
        if not (isinstance(self.settle_max_s, (int, float)) and math.isfinite(self.settle_max_s)
                and self.settle_max_s >= 0):
            raise InvalidConfig(f"ImpedanceConfig.settle_max_s must be a finite number >= 0, got {self.settle_max_s!r}")

    @property
    def stiffness(self) -> np.ndarray:
        """(6,) the diagonal of K, grip frame: N/m then N m/rad."""
        return np.array(self.stiffness_N_m + self.stiffness_Nm_rad)

    @property
    def limited(self) -> bool:
        return math.isfinite(self.force_limit_N) or math.isfinite(self.torque_limit_Nm)


@dataclass
class ImpedanceResult:
    """What one impedance motion did.

    Attributes:
        outcome: how it ended (:class:`ImpedanceOutcome`).
        control_steps / sim_s: control steps taken and simulated time spent, s.
        max_force_N / max_torque_Nm: largest norm of the external wrench at the wrist sensor (weight compensated).
        final_force_N / final_torque_Nm: the external wrench's norms at the end.
        limit_time_s: simulated time the limit was passed (None: never).
        final_pos_error_m / final_rot_error_rad: the grip site's error to the goal at the end (the original
            goal, also after a stop or a back-off).
        clipped_steps / max_torque_ratio: steps with a torque clipped; max |tau requested| / ctrl limit.
    """

    outcome: ImpedanceOutcome = ImpedanceOutcome.UNSETTLED
    control_steps: int = 0
    sim_s: float = 0.0
    max_force_N: float = 0.0
    max_torque_Nm: float = 0.0
    final_force_N: float = 0.0
    final_torque_Nm: float = 0.0
    limit_time_s: float | None = None
    final_pos_error_m: float = math.inf
    final_rot_error_rad: float = math.inf
    clipped_steps: int = 0
    max_torque_ratio: float = 0.0


@dataclass(frozen=True)
class _SetPoint:
    """Where the spring's other end is now: position, orientation, twist (6,) and acceleration (6,), world."""

    pos_world_m: np.ndarray
    R_world: np.ndarray
    twist_world: np.ndarray
    accel_world: np.ndarray


@dataclass
class _Target:
    """The moving set point: from ``start`` to ``goal`` over ``duration_s`` from ``t0_s`` (world frame)."""

    p0: np.ndarray
    R0: np.ndarray
    p1: np.ndarray
    R1: np.ndarray
    t0_s: float
    duration_s: float

    def at(self, t_s: float) -> _SetPoint:
        """The set point at time ``t_s``: pose, twist and acceleration (world frame)."""
        if self.duration_s <= 0.0 or self.done(t_s):
            return _SetPoint(self.p1, self.R1, np.zeros(6), np.zeros(6))
        s, ds, dds = law.min_jerk((t_s - self.t0_s) / self.duration_s)
        dr_world = self.R0 @ law.so3_log(self.R0.T @ self.R1)  # constant axis: the path is a geodesic
        dp = self.p1 - self.p0
        T = self.duration_s
        return _SetPoint(self.p0 + s * dp, law.so3_exp(s * dr_world) @ self.R0,
                         np.concatenate([dp, dr_world]) * (ds / T), np.concatenate([dp, dr_world]) * (dds / T**2))

    def done(self, t_s: float) -> bool:
        return t_s - self.t0_s >= self.duration_s - 1e-9


class _Kinematics:
    """The robot's own forward kinematics at its encoders: grip pose, Jacobian, the wrist sensor's frame."""

    def __init__(self, robot: BoundRobot) -> None:
        model = robot.model
        self.robot, self.model = robot, model
        self.data = mujoco.MjData(model)
        self.jac = np.zeros((6, model.nv))
        f = wrist_sensor_id(model, robot, mujoco.mjtSensor.mjSENS_FORCE)  # the sensor RobotIO reads
        self.site = -1 if f < 0 else int(model.sensor_objid[f])
        self.hand = -1 if f < 0 else int(model.site_bodyid[self.site])
        self.hand_mass_kg = 0.0 if f < 0 else float(model.body_subtreemass[self.hand])

    def update(self, q_rad: np.ndarray, finger_q_m: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Set the encoders; return (pos_world_m (3,), R_world_grip (3, 3), J_world (6, n_arm)) of the grip site."""
        r, d = self.robot, self.data
        d.qpos[r.arm_qpos_adr] = q_rad
        d.qpos[r.gripper_qpos_adr] = finger_q_m
        mujoco.mj_kinematics(self.model, d)
        mujoco.mj_comPos(self.model, d)
        i = r.grip_site_id
        mujoco.mj_jacSite(self.model, d, self.jac[:3], self.jac[3:], i)
        return d.site_xpos[i].copy(), d.site_xmat[i].reshape(3, 3).copy(), self.jac[:, r.arm_dof_adr].copy()

    def rest_reading(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(rest force N, rest torque N m, R_world_site): what the sensor reads from the hand's weight alone."""
        if self.site < 0:
            return np.zeros(3), np.zeros(3), np.eye(3)
        d = self.data
        R = d.site_xmat[self.site].reshape(3, 3)
        com_site = R.T @ (d.subtree_com[self.hand] - d.site_xpos[self.site])
        f, t = law.hand_gravity_reading(self.hand_mass_kg, com_site, R, self.model.opt.gravity)
        return f, t, R.copy()


def _external_wrench(io: RobotIO, kin: _Kinematics) -> tuple[np.ndarray, np.ndarray]:
    kin.update(io.arm_q_rad(), io.finger_q_m())
    f_rest, t_rest, R_world_site = kin.rest_reading()
    f, t = law.external_wrench_site(io.wrist_force_N(), io.wrist_torque_Nm(), f_rest, t_rest)
    return R_world_site @ f, t


class WristWrench:
    """The wrench the world puts on the hand: the wrist sensor's reading less the hand's own weight.

    The weight is the hand's (everything below the sensor, fingers included) from the robot's model, at the pose
    its encoders give; nothing else is read. Zeros for a robot without a wrist sensor. Not thread-safe (it owns
    one kinematics ``MjData``).
    """

    def __init__(self, robot: BoundRobot) -> None:
        self._kin = _Kinematics(robot)
        site = self._kin.site
        self.site_name: str | None = None if site < 0 else mujoco.mj_id2name(
            robot.model, mujoco.mjtObj.mjOBJ_SITE, site)
        """The sensor's site, None for a robot without a wrist force sensor."""

    def __call__(self, io: RobotIO) -> tuple[np.ndarray, np.ndarray]:
        """(force_world_N (3,), torque_site_Nm (3,)): force in the world frame; torque about the sensor's
        site, in its frame."""
        return _external_wrench(io, self._kin)


class CartesianImpedance:
    """Drives a bound robot's torque-controlled arm to grip-site poses under Cartesian impedance.

    Not thread-safe (it owns one kinematics ``MjData``).
    """

    def __init__(self, robot: BoundRobot, config: ImpedanceConfig | None = None) -> None:
        self.robot = robot
        self.config = config or ImpedanceConfig()
        model = robot.model
        self.substeps, self.dt_s = control_substeps(self.config.rate_hz, model.opt.timestep, "ImpedanceConfig")
        self._kin = _Kinematics(robot)
        self._lim = torque_limit(robot)
        self._M = np.zeros((model.nv, model.nv))

    # -- sensing ------------------------------------------------------------------------
    def external_wrench(self, io: RobotIO) -> tuple[np.ndarray, np.ndarray]:
        """(force_world_N (3,), torque_site_Nm (3,)): the wrench the world puts on the hand, from the wrist
        sensor less the hand's weight (its frame from the encoders). Force in the world frame; torque about
        the sensor's site, in its frame."""
        return _external_wrench(io, self._kin)

    def grip_pose(self, io: RobotIO) -> tuple[np.ndarray, np.ndarray]:
        """(pos_world_m, R_world_grip) of the grip site by the robot's own kinematics at its encoders."""
        p, R, _J = self._kin.update(io.arm_q_rad(), io.finger_q_m())
        return p, R

    # -- one control step ---------------------------------------------------------------
    def torque(self, io: RobotIO, sp: _SetPoint, q_posture_rad: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The law's arm torque (n_arm,) at the robot's state now, and the pose error (6,) in the grip frame."""
        cfg = self.config
        q, qd = io.arm_q_rad(), io.arm_qd_rad_s()
        p, R, J_world = self._kin.update(q, io.finger_q_m())
        M_arm, bias = io.arm_dynamics(self._M)
        J = law.jacobian_in_grip(J_world, R)
        lam, lam_sqrt, M_inv = law.cartesian_inertia(J, M_arm)
        K = cfg.stiffness
        D = np.diag(cfg.damping) if cfg.damping is not None else law.damping_matrix(
            K, np.array(cfg.damping_ratio), lam_sqrt)
        e = law.pose_error_grip(p, R, sp.pos_world_m, sp.R_world)
        v_des = np.concatenate([R.T @ sp.twist_world[:3], R.T @ sp.twist_world[3:]])
        a_des = np.concatenate([R.T @ sp.accel_world[:3], R.T @ sp.accel_world[3:]])
        wrench = lam @ a_des + K * e + D @ (v_des - J @ qd)
        tau_ns = law.posture_torque(q, qd, q_posture_rad, cfg.nullspace_stiffness_Nm_rad,
                                    cfg.nullspace_damping_ratio, M_arm)
        N_T = law.nullspace_projector_T(J, lam, M_inv)
        return law.impedance_torque(J, wrench, bias, N_T, tau_ns), e

    def _apply(self, io: RobotIO, tau: np.ndarray, gripper_ctrl: np.ndarray, res: ImpedanceResult,
               hook: StepHook | None) -> None:
        io.command(clip_to_actuators(tau, self.robot, self._lim, res), gripper_ctrl)
        go_on = io.step(self.substeps, hook)
        res.control_steps += 1
        res.sim_s += self.dt_s
        if not go_on:
            raise TrackingAborted(f"step hook stopped the impedance motion at t = {io.time_s:.3f} s")

    # -- public ------------------------------------------------------------------------
    def move_to(self, io: RobotIO, pos_world_m: np.ndarray, R_world_grip: np.ndarray, gripper_ctrl: np.ndarray,
                duration_s: float = 0.0, hook: StepHook | None = None,
                q_posture_rad: np.ndarray | None = None) -> ImpedanceResult:
        """Move the grip site to a pose under impedance, ending at a wrist limit as configured.

        Args:
            io: the robot's sensors and actuators (the physics is stepped through it).
            pos_world_m: (3,) goal position of the grip site, world, m.
            R_world_grip: (3, 3) goal orientation of the grip site.
            gripper_ctrl: (n_grip,) ctrl held on the gripper actuators.
            duration_s: time the set point takes from the pose now to the goal (minimum jerk); 0: a step.
            hook: :data:`StepHook` called after every control step.
            q_posture_rad: (n_arm,) the null-space posture (default: the configuration at the start).

        Raises:
            InvalidTarget: the goal is not finite or not a rotation, or the duration is negative.
            WristSensorMissing: a limit is configured and the robot has no wrist sensor.
            TrackingAborted: the hook returned False.
            SimulationDiverged: the state became non-finite.
        """
        p1, R1 = self._checked_goal(pos_world_m, R_world_grip, duration_s)
        if self.config.limited and not io.has_wrist_sensor:
            raise WristSensorMissing("ImpedanceConfig sets a wrist force/torque limit but the robot has no "
                                     "wrist force-torque sensor; set force_limit_N and torque_limit_Nm to math.inf")
        g = np.asarray(gripper_ctrl, dtype=float)
        q_post = io.arm_q_rad() if q_posture_rad is None else np.asarray(q_posture_rad, dtype=float)
        p0, R0 = self.grip_pose(io)
        return self._run(io, _Target(p0, R0, p1, R1, io.time_s, float(duration_s)), g, hook, q_post,
                         self.config.settle_max_s)

    def hold(self, io: RobotIO, duration_s: float, gripper_ctrl: np.ndarray,
             hook: StepHook | None = None) -> ImpedanceResult:
        """Hold the grip site where it is now under impedance for ``duration_s`` (limits checked as in a motion)."""
        if not (math.isfinite(duration_s) and duration_s >= 0):
            raise InvalidTarget(f"impedance hold duration_s must be a finite number >= 0, got {duration_s!r}")
        p, R = self.grip_pose(io)
        target = _Target(p, R, p, R, io.time_s, float(duration_s))
        return self._run(io, target, np.asarray(gripper_ctrl, dtype=float), hook, io.arm_q_rad(), 0.0)

    def _run(self, io: RobotIO, target: _Target, gripper_ctrl: np.ndarray, hook: StepHook | None,
             q_posture_rad: np.ndarray, settle_max_s: float) -> ImpedanceResult:
        """Step the law along ``target``, then settle (up to ``settle_max_s``); the limits end it early."""
        goal_p, goal_R = target.p1, target.R1
        res = ImpedanceResult()
        while True:
            tau, _ = self.torque(io, target.at(io.time_s), q_posture_rad)
            self._apply(io, tau, gripper_ctrl, res, hook)
            if self._limit_passed(io, res) and res.limit_time_s is None:
                target = self._after_limit(io, res)
                res.outcome = (ImpedanceOutcome.STOPPED if self.config.at_limit is LimitAction.STOP
                               else ImpedanceOutcome.BACKED_OFF)
            t_after = io.time_s - target.t0_s - target.duration_s
            if target.done(io.time_s) and (t_after >= settle_max_s - 1e-9 or self._settled(io, target, res)):
                break
        p, R = self.grip_pose(io)
        e = law.pose_error_grip(p, R, goal_p, goal_R)
        res.final_pos_error_m, res.final_rot_error_rad = float(np.linalg.norm(e[:3])), float(np.linalg.norm(e[3:]))
        if res.limit_time_s is None and self._settled(io, _Target(goal_p, goal_R, goal_p, goal_R, 0.0, 0.0), res):
            res.outcome = ImpedanceOutcome.REACHED
        return res

    # -- helpers ------------------------------------------------------------------------
    def _checked_goal(self, pos_world_m: np.ndarray, R_world_grip: np.ndarray,
                      duration_s: float) -> tuple[np.ndarray, np.ndarray]:
        p = np.asarray(pos_world_m, dtype=float).reshape(-1)
        R = np.asarray(R_world_grip, dtype=float)
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            raise InvalidTarget(f"impedance goal position must be 3 finite numbers, got {pos_world_m!r}")
        if R.shape != (3, 3) or not np.all(np.isfinite(R)) or not np.allclose(R.T @ R, np.eye(3), atol=1e-6) \
                or np.linalg.det(R) < 0:
            raise InvalidTarget(f"impedance goal orientation must be a rotation matrix, got {R_world_grip!r}")
        if not (math.isfinite(duration_s) and duration_s >= 0):
            raise InvalidTarget(f"impedance motion duration_s must be a finite number >= 0, got {duration_s!r}")
        return p, R

    def _limit_passed(self, io: RobotIO, res: ImpedanceResult) -> bool:
        """Record the external wrench's norms; whether either passed its limit now."""
        f, t = self.external_wrench(io)
        fn, tn = float(np.linalg.norm(f)), float(np.linalg.norm(t))
        res.final_force_N, res.final_torque_Nm = fn, tn
        res.max_force_N, res.max_torque_Nm = max(res.max_force_N, fn), max(res.max_torque_Nm, tn)
        return fn > self.config.force_limit_N or tn > self.config.torque_limit_Nm

    def _after_limit(self, io: RobotIO, res: ImpedanceResult) -> _Target:
        """The set point after a limit: the pose now (stop), or back along the contact force (back off)."""
        res.limit_time_s = io.time_s
        p, R = self.grip_pose(io)
        if self.config.at_limit is LimitAction.STOP:
            return _Target(p, R, p, R, io.time_s, 0.0)
        f, _t = self.external_wrench(io)
        away = f / max(float(np.linalg.norm(f)), 1e-9)
        return _Target(p, R, p + self.config.back_off_m * away, R, io.time_s, 0.2)

    def _settled(self, io: RobotIO, target: _Target, res: ImpedanceResult) -> bool:
        """At the target's end within tolerance, slow, and the wrist's wrench (last measured) within its limits."""
        cfg = self.config
        scale = 1.0 if res.limit_time_s is None else cfg.release_ratio
        if res.final_force_N > scale * cfg.force_limit_N or res.final_torque_Nm > scale * cfg.torque_limit_Nm:
            return False
        p, R, J = self._kin.update(io.arm_q_rad(), io.finger_q_m())
        e = law.pose_error_grip(p, R, target.p1, target.R1)
        qd = io.arm_qd_rad_s()
        return (float(np.linalg.norm(e[:3])) <= cfg.settle_tol_m and float(np.linalg.norm(e[3:])) <= cfg.settle_tol_rad
                and float(np.linalg.norm(J[:3] @ qd)) <= cfg.settle_vel_tol_m_s
                and float(np.max(np.abs(qd))) <= cfg.settle_joint_vel_tol_rad_s)


def hand_over_to_tracker(io: RobotIO, tracker: Tracker, gripper_ctrl: np.ndarray,
                         hook: StepHook | None = None) -> TrackingResult:
    """Give the arm to the joint-space ``tracker`` where it is: a trajectory from the encoders' (q, qd) to rest
    at q, tracked and settled. After it the tracker holds or plans from rest as usual.

    Raises:
        TrackingAborted / SimulationDiverged: as :meth:`Tracker.track`.
    """
    q, qd = io.arm_q_rad(), io.arm_qd_rad_s()
    traj = plan(q, q, TrajectoryConfig(rate_hz=tracker.config.rate_hz), qd_start=qd)
    return tracker.track(io, traj, gripper_ctrl, hook)
