"""Time-optimal, jerk-limited joint trajectories with ruckig, sampled at the control rate.

Limits are Franka Emika's datasheet values for the Panda ("Robot and interface
specifications", Franka Control Interface documentation): joint velocity
``qd_max``, acceleration ``qdd_max`` and jerk ``qddd_max`` per joint, scaled
down by :class:`TrajectoryConfig` so that the simulated torque motors track
them smoothly (robosuite's Panda actuators are clipped at 80 / 12 N m, and
the scene's fluid drag on the wrist grows with the square of its speed; see
:mod:`controllers.tracking`).

ruckig's intermediate-waypoint feature is not used (its free version sends
those problems to a remote service): a path through several configurations is
a chain of rest-to-rest segments, each starting from the previous segment's
end state (:func:`plan_chain`).
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import ruckig

from controllers.errors import InvalidConfig, InvalidTarget

# Franka Emika Panda, "Robot and interface specifications" (joint space limits).
PANDA_QD_MAX_RAD_S = (2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61)
PANDA_QDD_MAX_RAD_S2 = (15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0)
PANDA_QDDD_MAX_RAD_S3 = (7500.0, 3750.0, 5000.0, 6250.0, 7500.0, 10000.0, 10000.0)


def _scale(value: float, name: str) -> float:
    if not (isinstance(value, (int, float)) and math.isfinite(value) and 0.0 < value <= 1.0):
        raise InvalidConfig(f"TrajectoryConfig.{name} must be in (0, 1], got {value!r}")
    return float(value)


def _positive(values: Sequence[float], name: str) -> tuple[float, ...]:
    out = tuple(float(v) for v in values)
    if not out or not all(math.isfinite(v) and v > 0 for v in out):
        raise InvalidConfig(f"TrajectoryConfig.{name} must be positive numbers, got {values!r}")
    return out


@dataclass(frozen=True)
class TrajectoryConfig:
    """Kinematic limits of planned trajectories.

    Attributes:
        qd_max_rad_s / qdd_max_rad_s2 / qddd_max_rad_s3: per-joint datasheet limits, (n,).
        velocity_scale / acceleration_scale / jerk_scale: fractions in (0, 1] of
            those limits actually used.
        rate_hz: sampling rate of the planned trajectory (the control rate).
        max_speed_sum_rad_s: bound on sum_i |qd_i| along the trajectory, which bounds the
            hand's angular speed (every joint axis is a unit vector); a plan exceeding it is
            slowed down uniformly. None: no bound. robosuite's scene puts ~2 m fluid boxes
            on the Panda's fingertips, so the hand's angular speed costs wrist torque
            quadratically (see :mod:`controllers.tracking`).
    """

    qd_max_rad_s: tuple[float, ...] = PANDA_QD_MAX_RAD_S
    qdd_max_rad_s2: tuple[float, ...] = PANDA_QDD_MAX_RAD_S2
    qddd_max_rad_s3: tuple[float, ...] = PANDA_QDDD_MAX_RAD_S3
    velocity_scale: float = 0.35
    acceleration_scale: float = 0.3
    jerk_scale: float = 0.05
    rate_hz: float = 100.0
    max_speed_sum_rad_s: float | None = 1.5

    def __post_init__(self) -> None:
        for name in ("qd_max_rad_s", "qdd_max_rad_s2", "qddd_max_rad_s3"):
            object.__setattr__(self, name, _positive(getattr(self, name), name))
        n = len(self.qd_max_rad_s)
        if len(self.qdd_max_rad_s2) != n or len(self.qddd_max_rad_s3) != n:
            raise InvalidConfig("TrajectoryConfig: velocity, acceleration and jerk limits must have one value per joint")
        for name in ("velocity_scale", "acceleration_scale", "jerk_scale"):
            object.__setattr__(self, name, _scale(getattr(self, name), name))
        if not (math.isfinite(self.rate_hz) and self.rate_hz > 0):
            raise InvalidConfig(f"TrajectoryConfig.rate_hz must be positive, got {self.rate_hz!r}")
        if self.max_speed_sum_rad_s is not None and not (
                math.isfinite(self.max_speed_sum_rad_s) and self.max_speed_sum_rad_s > 0):
            raise InvalidConfig(
                f"TrajectoryConfig.max_speed_sum_rad_s must be positive or None, got {self.max_speed_sum_rad_s!r}"
            )

    @property
    def dofs(self) -> int:
        return len(self.qd_max_rad_s)

    @property
    def qd_limit_rad_s(self) -> np.ndarray:
        """The scaled velocity limit actually planned with, (n,)."""
        return np.array(self.qd_max_rad_s) * self.velocity_scale

    @property
    def qdd_limit_rad_s2(self) -> np.ndarray:
        return np.array(self.qdd_max_rad_s2) * self.acceleration_scale

    @property
    def qddd_limit_rad_s3(self) -> np.ndarray:
        return np.array(self.qddd_max_rad_s3) * self.jerk_scale


@dataclass(frozen=True, eq=False)
class JointTrajectory:
    """A planned trajectory sampled at a fixed rate.

    Attributes:
        t_s: (N,) sample times from the segment start, s; t_s[0] = 0, t_s[-1] = duration.
        q_rad (N, n), qd_rad_s (N, n), qdd_rad_s2 (N, n): positions, velocities, accelerations.
        duration_s: ruckig's exact duration, s.
        plan_wall_s: wall time of ruckig's calculate (all attempts), s.
    """

    t_s: np.ndarray
    q_rad: np.ndarray
    qd_rad_s: np.ndarray = field(repr=False)
    qdd_rad_s2: np.ndarray = field(repr=False)
    duration_s: float
    plan_wall_s: float

    @property
    def q_end(self) -> np.ndarray:
        return self.q_rad[-1]


def plan(q_start: np.ndarray, q_goal: np.ndarray, config: TrajectoryConfig | None = None,
         qd_start: np.ndarray | None = None, qdd_start: np.ndarray | None = None,
         straight: bool = False) -> JointTrajectory:
    """Time-optimal jerk-limited trajectory from a state to rest at ``q_goal``.

    Args:
        q_start / q_goal: (n,) joint positions, rad.
        config: limits and the sampling rate.
        qd_start / qdd_start: (n,) initial velocity / acceleration (default rest).
        straight: follow the straight joint-space line from rest (:func:`plan_straight`; default: ruckig's
            time synchronisation, every joint arriving together on its own profile, which bows the path
            off the line).

    Returns:
        The trajectory sampled every ``1 / rate_hz`` s, with the exact end state
        as the last sample (so the last interval may be shorter).

    Raises:
        InvalidTarget: non-finite or wrongly shaped input; ruckig rejects the input.
    """
    cfg = config or TrajectoryConfig()
    if straight:
        if any(v is not None and np.any(np.asarray(v, dtype=float) != 0.0) for v in (qd_start, qdd_start)):
            raise InvalidTarget("a straight trajectory starts at rest")
        return plan_straight(q_start, q_goal, cfg)
    n = cfg.dofs
    arrays = []
    for name, v in (("q_start", q_start), ("q_goal", q_goal), ("qd_start", qd_start), ("qdd_start", qdd_start)):
        a = np.zeros(n) if v is None else np.asarray(v, dtype=float)
        if a.shape != (n,) or not np.all(np.isfinite(a)):
            raise InvalidTarget(f"trajectory {name} {v!r} is not {n} finite values")
        arrays.append(a)
    q0, q1, qd0, qdd0 = arrays
    inp = ruckig.InputParameter(n)
    inp.current_position = q0.tolist()
    inp.current_velocity = qd0.tolist()
    inp.current_acceleration = qdd0.tolist()
    inp.target_position = q1.tolist()
    inp.target_velocity = [0.0] * n
    inp.target_acceleration = [0.0] * n
    wall = 0.0
    slow = 1.0
    for _ in range(4):
        traj, dt = _calculate(inp, cfg, slow, q0, q1)
        wall += dt
        out = sample(traj, cfg.rate_hz, wall)
        if cfg.max_speed_sum_rad_s is None:
            return out
        peak = float(np.max(np.sum(np.abs(out.qd_rad_s), axis=1)))
        if peak <= cfg.max_speed_sum_rad_s * 1.001:
            return out
        # Time scaling by k slows velocities by k, accelerations by k^2, jerks by k^3.
        slow *= 0.98 * cfg.max_speed_sum_rad_s / peak
    return out


def plan_straight(q_start: np.ndarray, q_goal: np.ndarray, config: TrajectoryConfig | None = None) -> JointTrajectory:
    """Rest-to-rest jerk-limited trajectory along the straight joint-space line from ``q_start`` to ``q_goal``.

    ruckig plans the path parameter s in [0, 1] (one degree of freedom) with the tightest of each joint's
    limits divided by its share of the move (and the bound on sum_i |qd_i|); q = q_start + s (q_goal - q_start)
    then meets every joint's limit. The community ruckig's phase synchronisation does not give this.

    Raises:
        InvalidTarget: non-finite or wrongly shaped input.
    """
    cfg = config or TrajectoryConfig()
    n = cfg.dofs
    q0, q1 = (np.asarray(v, dtype=float) for v in (q_start, q_goal))
    for name, a in (("q_start", q0), ("q_goal", q1)):
        if a.shape != (n,) or not np.all(np.isfinite(a)):
            raise InvalidTarget(f"trajectory {name} {a!r} is not {n} finite values")
    d = q1 - q0
    moving = np.abs(d) > 1e-12
    if not moving.any():
        z = np.zeros((1, n))
        return JointTrajectory(t_s=np.zeros(1), q_rad=q1[None].copy(), qd_rad_s=z, qdd_rad_s2=z.copy(),
                               duration_s=0.0, plan_wall_s=0.0)
    share = np.abs(d[moving])
    v = float(np.min(cfg.qd_limit_rad_s[moving] / share))
    if cfg.max_speed_sum_rad_s is not None:
        v = min(v, cfg.max_speed_sum_rad_s / float(np.sum(np.abs(d))))
    inp = ruckig.InputParameter(1)
    inp.current_position, inp.current_velocity, inp.current_acceleration = [0.0], [0.0], [0.0]
    inp.target_position, inp.target_velocity, inp.target_acceleration = [1.0], [0.0], [0.0]
    inp.max_velocity = [v]
    inp.max_acceleration = [float(np.min(cfg.qdd_limit_rad_s2[moving] / share))]
    inp.max_jerk = [float(np.min(cfg.qddd_limit_rad_s3[moving] / share))]
    traj = ruckig.Trajectory(1)
    t0 = time.perf_counter()
    result = ruckig.Ruckig(1).calculate(inp, traj)
    wall = time.perf_counter() - t0
    if result not in (ruckig.Result.Working, ruckig.Result.Finished):
        raise InvalidTarget(f"ruckig could not plan the straight path from {np.round(q0, 4).tolist()} to "
                            f"{np.round(q1, 4).tolist()}: {result}")
    s = sample(traj, cfg.rate_hz, wall)
    return JointTrajectory(t_s=s.t_s, q_rad=q0 + s.q_rad * d, qd_rad_s=s.qd_rad_s * d, qdd_rad_s2=s.qdd_rad_s2 * d,
                           duration_s=s.duration_s, plan_wall_s=wall)


def _calculate(inp: ruckig.InputParameter, cfg: TrajectoryConfig, slow: float, q0: np.ndarray,
               q1: np.ndarray) -> tuple[ruckig.Trajectory, float]:
    n = cfg.dofs
    inp.max_velocity = (cfg.qd_limit_rad_s * slow).tolist()
    inp.max_acceleration = (cfg.qdd_limit_rad_s2 * slow**2).tolist()
    inp.max_jerk = (cfg.qddd_limit_rad_s3 * slow**3).tolist()
    otg = ruckig.Ruckig(n)
    traj = ruckig.Trajectory(n)
    t0 = time.perf_counter()
    try:
        result = otg.calculate(inp, traj)
    except RuntimeError as exc:  # ruckig raises on invalid input
        raise InvalidTarget(f"ruckig rejected the trajectory input: {exc}") from None
    wall = time.perf_counter() - t0
    if result not in (ruckig.Result.Working, ruckig.Result.Finished):
        raise InvalidTarget(f"ruckig could not plan from {np.round(q0, 4).tolist()} to {np.round(q1, 4).tolist()}: {result}")
    return traj, wall


def sample(traj: ruckig.Trajectory, rate_hz: float, plan_wall_s: float = 0.0) -> JointTrajectory:
    """Sample a ruckig trajectory every ``1 / rate_hz`` s, ending exactly at its duration."""
    duration = float(traj.duration)
    n_int = max(0, math.ceil(duration * rate_hz - 1e-9))
    t = np.minimum(np.arange(n_int + 1) / rate_hz, duration)
    q, qd, qdd = [], [], []
    for ti in t:
        p, v, a = traj.at_time(float(ti))[:3]
        q.append(p)
        qd.append(v)
        qdd.append(a)
    return JointTrajectory(t_s=t, q_rad=np.array(q), qd_rad_s=np.array(qd), qdd_rad_s2=np.array(qdd),
                           duration_s=duration, plan_wall_s=plan_wall_s)


def plan_chain(q_waypoints: Sequence[np.ndarray], config: TrajectoryConfig | None = None) -> list[JointTrajectory]:
    """Rest-to-rest segments through ``q_waypoints`` (first = start), each from the previous end.

    Returns:
        ``len(q_waypoints) - 1`` trajectories.
    """
    if len(q_waypoints) < 2:
        raise InvalidTarget(f"a trajectory chain needs at least 2 configurations, got {len(q_waypoints)}")
    segments: list[JointTrajectory] = []
    q = np.asarray(q_waypoints[0], dtype=float)
    for q_next in q_waypoints[1:]:
        seg = plan(q, q_next, config)
        segments.append(seg)
        q = seg.q_end
    return segments
