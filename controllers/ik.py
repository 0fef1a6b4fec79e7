"""Differential inverse kinematics of the grip site with mink, iterated to convergence.

One :class:`IKSolver` per bound robot. ``solve`` drives the grip site to a
target pose (position in the world frame, metres; rotation ``R_world_grip``)
with a mink ``FrameTask`` on the grip site, a ``PostureTask`` towards a
comfortable configuration (low cost: it only shapes the redundant elbow and
regularises), ``ConfigurationLimit`` (with a margin) and ``VelocityLimit``
(Franka's joint velocity limits), solved by daqp at each iteration and
integrated until the residual is within tolerance.

Only the arm moves: the mink ``Configuration`` is built on the full model
(so frame names and kinematics are exactly the simulator's), but every other
degree of freedom (fingers, free-floating objects) is frozen by a
``DofFreezingTask`` equality constraint, and the non-arm coordinates are
kept at the model's ``qpos0`` (they do not move the grip site). The result is
an arm configuration only.

A target that is not finite, below the table or outside the workspace sphere
raises :class:`InvalidTarget` before any iteration; a target IK cannot reach
within tolerance raises :class:`TargetUnreachable` with the residual (or, with
``raise_on_failure=False``, returns an :class:`IKResult` whose ``converged``
is False, which the caller must check).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import mink
import mujoco
import numpy as np

from controllers.errors import InvalidConfig, InvalidTarget, TargetUnreachable
from controllers.robot import BoundRobot
from controllers.trajectory import PANDA_QD_MAX_RAD_S


@dataclass(frozen=True)
class IKConfig:
    """Settings of :class:`IKSolver`.

    Attributes:
        position_tol_m / rotation_tol_deg: convergence tolerances of the grip site pose.
        max_iters: iterations before giving up.
        dt_s: integration step of each differential-IK iteration (with the velocity
            limit it bounds the per-iteration joint step to ``qd_max * dt_s``).
        position_cost (1/m) / orientation_cost (1/rad): FrameTask weights.
        posture_cost: PostureTask weight (1/rad), small so it does not bias the pose.
        damping: Levenberg-Marquardt damping of the QP.
        limit_margin_rad: distance kept from every arm joint limit.
        velocity_limit_rad_s: per-joint |qd| bound used in the QP, (n_arm,).
        stall_iters: end a phase when the error has not improved by 1% in this many iterations
            (phase 1: frame + posture task; phase 2, only if phase 1 stalls short of the
            tolerance: frame task alone).
        solver: qpsolvers backend.
    """

    position_tol_m: float = 1e-3
    rotation_tol_deg: float = 0.5
    max_iters: int = 400
    dt_s: float = 0.05
    position_cost: float = 1.0
    orientation_cost: float = 1.0
    posture_cost: float = 1e-2
    damping: float = 1e-4
    limit_margin_rad: float = 0.03
    velocity_limit_rad_s: tuple[float, ...] = PANDA_QD_MAX_RAD_S
    stall_iters: int = 15
    solver: str = "daqp"

    def __post_init__(self) -> None:
        for name in ("position_tol_m", "rotation_tol_deg", "dt_s", "position_cost", "orientation_cost"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise InvalidConfig(f"IKConfig.{name} must be a positive number, got {v!r}")
        for name in ("posture_cost", "damping", "limit_margin_rad"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise InvalidConfig(f"IKConfig.{name} must be >= 0, got {v!r}")
        for name in ("max_iters", "stall_iters"):
            v = getattr(self, name)
            if not (isinstance(v, int) and v >= 1):
                raise InvalidConfig(f"IKConfig.{name} must be an integer >= 1, got {v!r}")
        vel = tuple(float(v) for v in self.velocity_limit_rad_s)
        if not all(math.isfinite(v) and v > 0 for v in vel):
            raise InvalidConfig(f"IKConfig.velocity_limit_rad_s must be positive, got {self.velocity_limit_rad_s!r}")
        object.__setattr__(self, "velocity_limit_rad_s", vel)


@dataclass(frozen=True)
class Workspace:
    """Where a grip-site target may be at all (checked before solving).

    Attributes:
        center_world_m: (3,) centre of the reach sphere (the arm's shoulder), world, m.
        max_radius_m: targets farther than this from the centre are nonsense.
        min_z_world_m: targets lower than this (the table top) are nonsense.
    """

    center_world_m: tuple[float, float, float]
    max_radius_m: float
    min_z_world_m: float

    def __post_init__(self) -> None:
        c = tuple(float(v) for v in self.center_world_m)
        if len(c) != 3 or not all(math.isfinite(v) for v in c):
            raise InvalidConfig(f"Workspace.center_world_m must be 3 finite numbers, got {self.center_world_m!r}")
        object.__setattr__(self, "center_world_m", c)
        if not (math.isfinite(self.max_radius_m) and self.max_radius_m > 0):
            raise InvalidConfig(f"Workspace.max_radius_m must be positive, got {self.max_radius_m!r}")
        if not math.isfinite(self.min_z_world_m):
            raise InvalidConfig(f"Workspace.min_z_world_m must be finite, got {self.min_z_world_m!r}")

    @classmethod
    def for_robot(cls, robot: BoundRobot, data: mujoco.MjData, table_top_z_m: float,
                  shoulder_height_m: float = 0.333, max_radius_m: float = 1.05) -> Workspace:
        """A workspace centred on the shoulder above the robot's base body.

        The defaults are the Panda's: joint 2 is 0.333 m above the base, and the
        855 mm datasheet reach to the flange plus the ~0.2 m hand and fingers
        bound the grip site.
        """
        if robot.base_body_id < 0:
            raise InvalidConfig("Workspace.for_robot needs RobotConfig.base_body")
        base = data.xpos[robot.base_body_id]
        return cls((float(base[0]), float(base[1]), float(base[2]) + shoulder_height_m), max_radius_m,
                   float(table_top_z_m))

    def check(self, pos_world_m: np.ndarray) -> None:
        """Raise :class:`InvalidTarget` unless ``pos_world_m`` (3,) is a sane target."""
        p = np.asarray(pos_world_m, dtype=float)
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            raise InvalidTarget(f"target position {pos_world_m!r} is not 3 finite numbers")
        if p[2] < self.min_z_world_m:
            raise InvalidTarget(f"target z {p[2]:.4f} m is below the table top z {self.min_z_world_m:.4f} m")
        d = float(np.linalg.norm(p - np.array(self.center_world_m)))
        if d > self.max_radius_m:
            raise InvalidTarget(
                f"target {np.round(p, 4).tolist()} is {d:.3f} m from the shoulder, outside the "
                f"{self.max_radius_m:.3f} m workspace"
            )


@dataclass(frozen=True, eq=False)
class IKResult:
    """Outcome of one IK solve.

    Attributes:
        q: (n_arm,) arm configuration, rad (the last iterate when not converged).
        position_error_m: grip site position residual at ``q``, m.
        rotation_error_deg: grip site rotation residual at ``q``, degrees.
        iterations: differential-IK iterations used.
        converged: both residuals within the configured tolerances.
        wall_s: wall time of the solve, s.
        target_pos_world_m (3,), target_R_world_grip (3, 3): the target.
    """

    q: np.ndarray
    position_error_m: float
    rotation_error_deg: float
    iterations: int
    converged: bool
    wall_s: float
    target_pos_world_m: np.ndarray = field(repr=False)
    target_R_world_grip: np.ndarray = field(repr=False)


def rotation_angle_deg(R_a: np.ndarray, R_b: np.ndarray) -> float:
    """Angle of the relative rotation ``R_a^T R_b``, degrees, in [0, 180]."""
    c = (np.trace(R_a.T @ R_b) - 1.0) / 2.0
    return math.degrees(math.acos(min(1.0, max(-1.0, c))))


def is_rotation(R: np.ndarray, tol: float = 1e-6) -> bool:
    """Whether ``R`` (3, 3) is a finite proper rotation matrix."""
    R = np.asarray(R, dtype=float)
    return (R.shape == (3, 3) and bool(np.all(np.isfinite(R)))
            and np.allclose(R.T @ R, np.eye(3), atol=tol) and abs(np.linalg.det(R) - 1.0) < tol)


def arm_configuration_limit(robot: BoundRobot, margin_rad: float) -> mink.ConfigurationLimit:
    """mink's ConfigurationLimit restricted to the arm joints, ``margin_rad`` inside their ranges.

    (mink's own applies to every limited joint of the model, and a margin on the
    4 cm finger joints would make the QP infeasible; the fingers are frozen anyway.)
    """
    model = robot.model
    limit = mink.ConfigurationLimit(model)
    dofs = np.asarray(robot.arm_dof_adr, dtype=int)
    limit.indices = dofs
    limit.projection_matrix = np.eye(model.nv)[dofs]
    lower = np.full(model.nq, -mujoco.mjMAXVAL)
    upper = np.full(model.nq, mujoco.mjMAXVAL)
    lower[robot.arm_qpos_adr] = robot.arm_q_min_rad + margin_rad
    upper[robot.arm_qpos_adr] = robot.arm_q_max_rad - margin_rad
    limit.lower, limit.upper = lower, upper
    return limit


class IKSolver:
    """Grip-site IK for one bound robot (not thread-safe: it owns one mink Configuration)."""

    def __init__(self, robot: BoundRobot, config: IKConfig | None = None, workspace: Workspace | None = None):
        self.robot = robot
        self.config = config or IKConfig()
        self.workspace = workspace
        cfg = self.config
        model = robot.model
        if len(cfg.velocity_limit_rad_s) != robot.n_arm:
            raise InvalidConfig(
                f"IKConfig.velocity_limit_rad_s has {len(cfg.velocity_limit_rad_s)} values for {robot.n_arm} arm joints"
            )
        self._configuration = mink.Configuration(model)
        self._q_full = model.qpos0.copy()
        self._frame_task = mink.FrameTask(
            frame_name=robot.config.grip_site, frame_type="site",
            position_cost=cfg.position_cost, orientation_cost=cfg.orientation_cost, lm_damping=0.0,
        )
        self._posture_task = mink.PostureTask(model, cost=self._posture_cost_vector())
        self._limits: list[mink.Limit] = [
            arm_configuration_limit(robot, cfg.limit_margin_rad),
            mink.VelocityLimit(model, dict(zip(robot.config.arm_joints, cfg.velocity_limit_rad_s))),
        ]
        frozen = sorted(set(range(model.nv)) - set(int(i) for i in robot.arm_dof_adr))
        self._constraints = [mink.DofFreezingTask(model, dof_indices=frozen)] if frozen else []
        self._lo = robot.arm_q_min_rad + cfg.limit_margin_rad
        self._hi = robot.arm_q_max_rad - cfg.limit_margin_rad

    def _posture_cost_vector(self) -> np.ndarray:
        # One cost per dof (mink zeroes the free joints' error); only the arm's are non-zero.
        cost = np.zeros(self.robot.model.nv)
        cost[self.robot.arm_dof_adr] = self.config.posture_cost
        return cost

    def forward(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Grip site pose at arm configuration ``q`` (n_arm,): (pos_world_m (3,), R_world_grip (3, 3))."""
        self._q_full[self.robot.arm_qpos_adr] = q
        self._configuration.update(self._q_full)
        T = self._configuration.get_transform_frame_to_world(self.robot.config.grip_site, "site")
        return T.translation().copy(), T.rotation().as_matrix().copy()

    def solve(self, pos_world_m: np.ndarray, R_world_grip: np.ndarray, q_init: np.ndarray,
              q_posture: np.ndarray | None = None, raise_on_failure: bool = True) -> IKResult:
        """Arm configuration putting the grip site at the target pose.

        Args:
            pos_world_m: (3,) target position of the grip site, world frame, m.
            R_world_grip: (3, 3) target rotation of the grip site frame in the world.
            q_init: (n_arm,) seed, rad; clipped into the joint ranges (minus the margin).
                The solution is the one reached continuously from it (so the seed
                chooses e.g. the wrist branch).
            q_posture: (n_arm,) posture the PostureTask pulls towards; default ``q_init``.
            raise_on_failure: raise :class:`TargetUnreachable` when not converged
                (default), else return the result with ``converged`` False.

        Raises:
            InvalidTarget: target not finite, not a rotation, below the table or
                outside the workspace.
            TargetUnreachable: no convergence within ``max_iters`` (message holds the residual).
        """
        t0 = time.perf_counter()
        cfg = self.config
        p_t, R_t, q0, posture = self._checked_target(pos_world_m, R_world_grip, q_init, q_posture)
        self._set_target_and_seed(p_t, R_t, q0, posture)
        pos_err, rot_err, it = self._iterate(p_t, R_t)
        q = self._configuration.data.qpos[self.robot.arm_qpos_adr].copy()
        converged = pos_err <= cfg.position_tol_m and rot_err <= cfg.rotation_tol_deg
        result = IKResult(q=q, position_error_m=pos_err, rotation_error_deg=rot_err, iterations=it,
                          converged=converged, wall_s=time.perf_counter() - t0,
                          target_pos_world_m=p_t.copy(), target_R_world_grip=R_t.copy())
        if not converged and raise_on_failure:
            raise TargetUnreachable(
                f"IK did not reach grip target {np.round(p_t, 4).tolist()}: residual "
                f"{pos_err * 1e3:.1f} mm, {rot_err:.2f} deg after {it} iterations "
                f"(tolerance {cfg.position_tol_m * 1e3:.1f} mm, {cfg.rotation_tol_deg:.2f} deg)"
            )
        return result

    def _checked_target(self, pos_world_m: np.ndarray, R_world_grip: np.ndarray, q_init: np.ndarray,
                        q_posture: np.ndarray | None) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The target and seed of :meth:`solve` as float arrays, checked: (p_t (3,) world m, R_t (3, 3),
        q0 (n_arm,) rad and the posture (n_arm,) rad, both clipped into the ranges minus the margin).

        Raises:
            InvalidTarget: a target or seed that is not finite, not a rotation, or outside the workspace.
        """
        p_t = np.asarray(pos_world_m, dtype=float)
        R_t = np.asarray(R_world_grip, dtype=float)
        if p_t.shape != (3,) or not np.all(np.isfinite(p_t)):
            raise InvalidTarget(f"target position {pos_world_m!r} is not 3 finite numbers")
        if not is_rotation(R_t, tol=1e-4):
            raise InvalidTarget(f"target rotation is not a proper rotation matrix: {np.round(R_t, 4).tolist()}")
        if self.workspace is not None:
            self.workspace.check(p_t)
        q0 = np.asarray(q_init, dtype=float)
        if q0.shape != (self.robot.n_arm,) or not np.all(np.isfinite(q0)):
            raise InvalidTarget(f"IK seed {q_init!r} is not {self.robot.n_arm} finite joint values")
        q0 = np.clip(q0, self._lo, self._hi)
        posture = q0 if q_posture is None else np.clip(np.asarray(q_posture, dtype=float), self._lo, self._hi)
        return p_t, R_t, q0, posture

    def _set_target_and_seed(self, p_t: np.ndarray, R_t: np.ndarray, q0: np.ndarray, posture: np.ndarray) -> None:
        """Set the frame task on the target pose, the posture task on ``posture`` and the configuration to
        the seed ``q0`` (the non-arm coordinates at the model's ``qpos0``)."""
        target = mink.SE3.from_rotation_and_translation(mink.SO3.from_matrix(R_t), p_t)
        self._frame_task.set_target(target)
        q_full = self.robot.model.qpos0.copy()
        q_full[self.robot.arm_qpos_adr] = posture
        self._posture_task.set_target(q_full)
        q_full[self.robot.arm_qpos_adr] = q0
        self._configuration.update(q_full)

    def _iterate(self, p_t: np.ndarray, R_t: np.ndarray) -> tuple[float, float, int]:
        """Differential-IK iterations from the seed :meth:`_set_target_and_seed` set, until the grip site is
        within tolerance of (p_t, R_t), stalls or runs out of iterations: (position error m, rotation error
        deg, iterations)."""
        cfg = self.config
        conf = self._configuration
        site = self.robot.grip_site_id

        def residual() -> tuple[float, float]:
            p = conf.data.site_xpos[site]
            R = conf.data.site_xmat[site].reshape(3, 3)
            return float(np.linalg.norm(p - p_t)), rotation_angle_deg(R, R_t)

        def done() -> bool:
            return pos_err <= cfg.position_tol_m and rot_err <= cfg.rotation_tol_deg

        pos_err, rot_err = residual()
        it = 0
        # Phase 1 shapes the posture; if the (small) posture pull stalls it short of the
        # tolerance, phase 2 drops the posture task and converges on the frame task alone.
        for tasks in ([self._frame_task, self._posture_task], [self._frame_task]):
            best, best_it = math.inf, it
            while not done() and it < cfg.max_iters:
                vel = mink.solve_ik(conf, tasks, cfg.dt_s, cfg.solver, damping=cfg.damping,
                                    limits=self._limits, constraints=self._constraints)
                conf.integrate_inplace(vel, cfg.dt_s)
                it += 1
                pos_err, rot_err = residual()
                score = pos_err + math.radians(rot_err) * 0.1
                if score < 0.99 * best:
                    best, best_it = score, it
                elif it - best_it >= cfg.stall_iters:
                    break
            if done():
                break
        return pos_err, rot_err, it
