"""Pick and place motion primitives for a top-down parallel-jaw grasp of a nut handle.

Targets are world-frame keypoints from perception (the caller's), never the
simulator's object poses:

- :meth:`MotionPrimitives.pick` takes the handle and nut-centre keypoints and
  the grasp offset along centre -> handle; it goes above the grasp point with
  the fingers closing across the handle bar, descends, closes, checks the
  grasp (a gripper that closed fully has missed) and lifts. It returns a
  :class:`GraspRecord`: where the *perceived* nut centre sits in the gripper
  frame, computed at grasp time from the keypoints and the arm's own forward
  kinematics.
- :meth:`MotionPrimitives.place` takes the peg-top keypoint and that record;
  it carries the nut so its centre is over the peg with the handle pointing
  at ``place_handle_yaw_world_rad`` (default: at the robot, -x), descends
  until the centre is ``release_depth_m`` down the peg, opens (the nut drops
  the rest of the way) and retreats straight up until the gripper is clear.
- :meth:`MotionPrimitives.move_to_joints` moves to a joint configuration.

Every Cartesian waypoint is solved by :class:`~controllers.ik.IKSolver` (a
non-converged waypoint fails the primitive), joined by ruckig segments
(:mod:`controllers.trajectory`) and tracked by computed torque
(:mod:`controllers.tracking`). Waypoints above objects are high enough that
the joint-space segments between them keep the hand clear of table and pegs.

Wrist yaw. Joint 7 of the Panda spans ~332 degrees, so some hand yaws can be
reached on two branches (q7 and q7 +- 2 pi) and a 28 degree band on none. The
grasp is symmetric under a half turn of the hand, so :meth:`pick` chooses the
side (hand yaw = handle azimuth +- 90 degrees) and the branch whose q7 keeps
the largest margin to the limits both at the grasp and at the predicted
placing yaw; joint-space motion between the chosen configurations then never
leaves the limits. The prediction assumes the arm's first joint is the base
yaw and its last the wrist roll about the grip site's z axis (the Panda's).

Failures are reported, not raised: the result's ``failure`` holds the reason
and ``error`` the exception itself (``InvalidTarget``,
``TargetUnreachable``, ``GraspFailed``, ``TrackingAborted``,
``SimulationDiverged``: :mod:`controllers.errors`).

The grasp's geometry (hand orientations, grasp points, wrist branches) lives in
:mod:`controllers.grasp_geometry`, the results in :mod:`controllers.primitive_results`;
both are importable from here as well.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import mujoco
import numpy as np

from controllers.errors import ControllerError, GraspFailed, InvalidConfig, InvalidTarget, TargetUnreachable
from controllers.grasp_geometry import (
    TWO_PI,
    R_world_grip_tilted,
    R_world_grip_topdown,
    azimuth_rad,
    branches_rad,
    fingertip_depth_tilted_m,
    grasp_point_world_m,
    grip_yaw_rad,
    limit_margin_rad,
    place_turns_rad,
    wrap_pi,
)
from controllers.gripper import GraspCheckConfig, check_grasp
from controllers.ik import IKConfig, IKResult, IKSolver, Workspace
from controllers.primitive_results import GraspRecord, PickPlan, PrimitiveResult
from controllers.robot import BoundRobot
from controllers.sensors import RobotIO, StepHook, TruthUnavailable
from controllers.tracking import Tracker, TrackingConfig
from controllers.trajectory import TrajectoryConfig, plan


# -- configs ------------------------------------------------------------------------------
@dataclass(frozen=True)
class PrimitiveConfig:
    """Geometry and timing of the pick / place primitives (world frame, metres, seconds).

    Attributes:
        approach_height_m: pre-grasp height of the grip site above the grasp point.
        grasp_height_m: grip site height above the object's keypoint height (the mean of the
            handle and centre keypoints' z, which lie on one flat object) when closing.
        fingertip_depth_m: how far the fingertips reach below the grip site (~9 mm on the
            Panda gripper); with a workspace, the grasp is kept ``fingertip_depth_m + 2 mm``
            above its floor (the table) whatever the perceived height.
        fingertip_half_width_m: half the fingertips' width across the closing direction (a tilted
            hand's lower corner reaches that much further down, times the tilt's sine).
        lift_height_m: grip site height above the grasp point after lifting.
        close_s / open_s: time the arm holds still while the fingers close / open.
        peg_clearance_m: nut centre height above the peg-top keypoint before descending.
        release_depth_m: nut centre depth below the peg top where the gripper opens.
        retreat_height_m: grip site rise after opening.
        place_handle_yaw_world_rad: handle azimuth while placing (pi: pointing at a robot on -x).
        q7_margin_rad: least distance kept between the wrist roll and its limits when choosing a branch.
        min_handle_distance_m: handle and centre keypoints closer than this are nonsense.
    """

    approach_height_m: float = 0.10
    grasp_height_m: float = 0.004
    fingertip_depth_m: float = 0.0092
    fingertip_half_width_m: float = 0.012
    lift_height_m: float = 0.17
    close_s: float = 0.5
    open_s: float = 0.3
    peg_clearance_m: float = 0.04
    release_depth_m: float = 0.05
    retreat_height_m: float = 0.10
    place_handle_yaw_world_rad: float = math.pi
    q7_margin_rad: float = 0.1
    min_handle_distance_m: float = 0.02

    def __post_init__(self) -> None:
        for name in ("approach_height_m", "lift_height_m", "close_s", "open_s", "peg_clearance_m",
                     "retreat_height_m", "min_handle_distance_m"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise InvalidConfig(f"PrimitiveConfig.{name} must be a positive number, got {v!r}")
        if not (math.isfinite(self.fingertip_half_width_m) and self.fingertip_half_width_m >= 0):
            raise InvalidConfig(f"PrimitiveConfig.fingertip_half_width_m must be >= 0, got {self.fingertip_half_width_m!r}")
        for name in ("grasp_height_m", "fingertip_depth_m", "release_depth_m", "place_handle_yaw_world_rad", "q7_margin_rad"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v)):
                raise InvalidConfig(f"PrimitiveConfig.{name} must be a finite number, got {v!r}")


@dataclass(frozen=True)
class PickApproach:
    """How :meth:`MotionPrimitives.pick` comes down to the grasp (the defaults: straight down, ruckig's moves).

    Attributes:
        lean_rad: the hand's lean about its closing axis, out along centre -> handle (negative: in, over the
            object), within +-90 degrees (see :meth:`MotionPrimitives.plan_pick`; 0: straight down).
        straight_descent: the moves down to the grasp, up to the lift and back after a miss follow the
            straight joint-space line (:func:`controllers.trajectory.plan`'s ``straight``), as a clearance
            check along that line assumes.
        pre_grasp_min_z_m: the pre-grasp at least this high, world m (see :meth:`MotionPrimitives.plan_pick`;
            None: the config's approach height only).
        plan: the waypoints already solved for this pick with these settings and the same keypoints and place
            hint (:func:`controllers.pick_choice.choose_pick`'s choice); used when the arm still stands where
            it was planned from, else the pick plans again.

    The values are checked when the pick plans (a bad one fails the pick's result, :class:`InvalidTarget`).
    """

    lean_rad: float = 0.0
    straight_descent: bool = False
    pre_grasp_min_z_m: float | None = None
    plan: PickPlan | None = None


@dataclass(frozen=True, eq=False)
class _Candidate:
    ik: IKResult
    score: float


def _finite3(v: np.ndarray, what: str) -> np.ndarray:
    a = np.asarray(v, dtype=float)
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise InvalidTarget(f"{what} {v!r} is not 3 finite numbers")
    return a


class MotionPrimitives:
    """Pick / place / move primitives for one bound robot on one model.

    Args:
        robot: the bound robot.
        workspace: sanity bounds for every Cartesian target (None: no check).
        config / ik_config / trajectory_config / tracking_config / grasp_config:
            settings; the trajectory's ``rate_hz`` must equal the tracker's.
    """

    def __init__(self, robot: BoundRobot, workspace: Workspace | None = None,
                 config: PrimitiveConfig | None = None, ik_config: IKConfig | None = None,
                 trajectory_config: TrajectoryConfig | None = None,
                 tracking_config: TrackingConfig | None = None, grasp_config: GraspCheckConfig | None = None):
        self.robot = robot
        self.config = config or PrimitiveConfig()
        self.ik = IKSolver(robot, ik_config, workspace)
        self.tracker = Tracker(robot, tracking_config)
        self.trajectory_config = trajectory_config or TrajectoryConfig(rate_hz=self.tracker.config.rate_hz)
        if abs(self.trajectory_config.rate_hz - self.tracker.config.rate_hz) > 1e-9:
            raise InvalidConfig(
                f"trajectory rate {self.trajectory_config.rate_hz} Hz differs from the tracker's "
                f"{self.tracker.config.rate_hz} Hz"
            )
        if self.trajectory_config.dofs != robot.n_arm:
            raise InvalidConfig(
                f"trajectory limits are for {self.trajectory_config.dofs} joints, the arm has {robot.n_arm}"
            )
        self.grasp_config = grasp_config or GraspCheckConfig()
        data = mujoco.MjData(robot.model)
        mujoco.mj_kinematics(robot.model, data)
        # Azimuths for the base-yaw prediction are taken about the first arm joint's axis.
        self._base_xy = data.xanchor[robot.arm_joint_ids[0], :2].copy()
        self._q7_lo = float(robot.arm_q_min_rad[-1])
        self._q7_hi = float(robot.arm_q_max_rad[-1])

    @property
    def base_xy_world_m(self) -> np.ndarray:
        """(2,) where the arm's first joint axis meets the floor plane, world m (azimuths are taken about it)."""
        return self._base_xy.copy()

    # -- helpers ---------------------------------------------------------------------------
    def _az(self, pos_world_m: np.ndarray) -> float:
        return azimuth_rad(np.asarray(pos_world_m)[:2] - self._base_xy)

    def _q7_guess(self, q_seed: np.ndarray, pos_world_m: np.ndarray, yaw_rad: float) -> tuple[float, float]:
        """(q1, q7) predicted for a top-down grip at ``pos_world_m`` with hand yaw ``yaw_rad`` (unwrapped
        near the seed): hand yaw ~ q1 - q7 + const for a downward hand."""
        p_s, R_s = self.ik.forward(q_seed)
        d_q1 = wrap_pi(self._az(pos_world_m) - self._az(p_s))
        d_yaw = wrap_pi(yaw_rad - grip_yaw_rad(R_s))
        return float(q_seed[0] + d_q1), float(q_seed[-1] + d_q1 - d_yaw)

    def _solve_branches(self, pos_world_m: np.ndarray, yaw_rad: float, q_seed: np.ndarray,
                        tilt_rad: float = 0.0) -> list[IKResult]:
        """Converged IK solutions for the hand at ``yaw_rad`` tilted by ``tilt_rad`` (:func:`R_world_grip_tilted`),
        one per admissible wrist branch (seeded from ``q_seed``)."""
        q1, q7 = self._q7_guess(q_seed, pos_world_m, yaw_rad)
        R = R_world_grip_tilted(yaw_rad, tilt_rad)
        out = []
        last: IKResult | None = None
        for q7_b in branches_rad(q7, self._q7_lo, self._q7_hi, self.config.q7_margin_rad):
            seed = np.array(q_seed, dtype=float)
            seed[0], seed[-1] = q1, q7_b
            posture = self.robot.init_qpos.copy()
            posture[0], posture[-1] = q1, q7_b
            res = self.ik.solve(pos_world_m, R, seed, q_posture=posture, raise_on_failure=False)
            last = res
            if res.converged:
                out.append(res)
        if not out:
            detail = (f"residual {last.position_error_m * 1e3:.1f} mm, {last.rotation_error_deg:.2f} deg"
                      if last is not None else "no wrist branch inside the joint-7 limits")
            tilt = "" if tilt_rad == 0.0 else f" tilted {math.degrees(tilt_rad):.0f} deg"
            raise TargetUnreachable(
                f"no IK solution for a top-down grip{tilt} at {np.round(pos_world_m, 4).tolist()} with hand yaw "
                f"{math.degrees(yaw_rad):.1f} deg: {detail}"
            )
        return out

    def _chain(self, pos_world_m: np.ndarray, R: np.ndarray, q_seed: np.ndarray, res: PrimitiveResult) -> np.ndarray:
        """IK of a waypoint near the previous one (seeded, posture = seed); raises if not converged."""
        r = self.ik.solve(pos_world_m, R, q_seed, q_posture=q_seed, raise_on_failure=False)
        res.ik.append(r)
        if not r.converged:
            raise TargetUnreachable(
                f"IK did not reach waypoint {np.round(pos_world_m, 4).tolist()}: residual "
                f"{r.position_error_m * 1e3:.1f} mm, {r.rotation_error_deg:.2f} deg after {r.iterations} iterations"
            )
        return r.q

    def _move(self, io: RobotIO, q_goal: np.ndarray, gripper_ctrl: np.ndarray, hook: StepHook | None,
              res: PrimitiveResult, straight: bool = False) -> None:
        traj = plan(io.arm_q_rad(), q_goal, self.trajectory_config, straight=straight)
        res.ruckig_wall_s.append(traj.plan_wall_s)
        res.segment_durations_s.append(traj.duration_s)
        res.tracking.merge(self.tracker.track(io, traj, gripper_ctrl, hook))

    def _hold(self, io: RobotIO, q: np.ndarray, duration_s: float, gripper_ctrl: np.ndarray,
              hook: StepHook | None, res: PrimitiveResult) -> None:
        res.tracking.merge(self.tracker.hold(io, q, duration_s, gripper_ctrl, hook))

    def _run(self, name: str, io: RobotIO, body: Callable[[PrimitiveResult], None]) -> PrimitiveResult:
        """Run ``body`` (which fills ``res``); a ControllerError becomes a failed result with its reason."""
        res = PrimitiveResult(name=name)
        t0, sim0 = time.perf_counter(), io.time_s
        try:
            body(res)
            res.success = True
        except TruthUnavailable:
            raise  # a leak of ground truth is a bug, never a failed motion
        except ControllerError as exc:
            res.success = False
            res.failure = f"{name}: {exc}"
            res.error = exc
        res.wall_s = time.perf_counter() - t0
        res.sim_s = io.time_s - sim0
        return res

    # -- primitives ------------------------------------------------------------------------
    def move_to_joints(self, io: RobotIO, q: np.ndarray, gripper_ctrl: np.ndarray | None = None,
                       hook: StepHook | None = None) -> PrimitiveResult:
        """Move the arm to configuration ``q`` (n_arm,) rad, gripper ctrl held (default: as now)."""

        def body(res: PrimitiveResult) -> None:
            qg = np.asarray(q, dtype=float)
            if qg.shape != (self.robot.n_arm,) or not np.all(np.isfinite(qg)):
                raise InvalidTarget(f"joint target {q!r} is not {self.robot.n_arm} finite values")
            if not self.robot.within_limits(qg):
                raise InvalidTarget(f"joint target {np.round(qg, 4).tolist()} is outside the joint ranges")
            g = io.gripper_command() if gripper_ctrl is None else gripper_ctrl
            self._move(io, qg, np.asarray(g, dtype=float), hook, res)

        return self._run("move_to_joints", io, body)

    def plan_pick(self, q_now: np.ndarray, handle_world_m: np.ndarray, center_world_m: np.ndarray,
                  grasp_offset_m: float, place_hint_world_m: np.ndarray | None = None,
                  res: PrimitiveResult | None = None, lean_rad: float = 0.0,
                  pre_grasp_min_z_m: float | None = None) -> PickPlan:
        """The joint configurations of :meth:`pick` from ``q_now`` (IK only, nothing moves).

        ``lean_rad`` tilts the hand about its closing axis so that it leans out along centre -> handle
        (negative: in, over the object); 0 grasps straight down. ``pre_grasp_min_z_m`` raises the
        pre-grasp to at least that height (the fingertips above the tops of pegs around), from where the
        hand comes straight down.

        Raises:
            InvalidTarget / WorkspaceViolation: keypoints that make no grasp.
            TargetUnreachable: no grasp side has an IK solution at every waypoint.
        """
        cfg = self.config
        res = res if res is not None else PrimitiveResult("pick")
        n_solved = len(res.ik)
        handle = _finite3(handle_world_m, "handle keypoint")
        center = _finite3(center_world_m, "centre keypoint")
        if not math.isfinite(grasp_offset_m):
            raise InvalidTarget(f"grasp offset {grasp_offset_m!r} is not finite")
        if not (math.isfinite(lean_rad) and abs(lean_rad) < math.pi / 2):
            raise InvalidTarget(f"lean {lean_rad!r} rad is not within +-90 degrees")
        if np.linalg.norm((handle - center)[:2]) < cfg.min_handle_distance_m:
            raise InvalidTarget(
                f"handle {np.round(handle, 4).tolist()} and centre {np.round(center, 4).tolist()} keypoints "
                f"are closer than {cfg.min_handle_distance_m} m: no handle direction"
            )
        p_grasp, u = grasp_point_world_m(handle, center, grasp_offset_m)
        p_grasp[2] = 0.5 * (handle[2] + center[2]) + cfg.grasp_height_m
        if self.ik.workspace is not None:
            self.ik.workspace.check(p_grasp)
            depth = (cfg.fingertip_depth_m if lean_rad == 0.0 else
                     fingertip_depth_tilted_m(cfg.fingertip_depth_m, cfg.fingertip_half_width_m, lean_rad))
            p_grasp[2] = max(p_grasp[2], self.ik.workspace.min_z_world_m + depth + 0.002)
        p_pre = p_grasp + np.array([0.0, 0.0, cfg.approach_height_m])
        if pre_grasp_min_z_m is not None:
            if not math.isfinite(pre_grasp_min_z_m):
                raise InvalidTarget(f"pre-grasp height {pre_grasp_min_z_m!r} is not finite")
            p_pre[2] = max(p_pre[2], pre_grasp_min_z_m)
        p_lift = p_grasp + np.array([0.0, 0.0, cfg.lift_height_m])
        if self.ik.workspace is not None:
            for p in (p_grasp, p_pre, p_lift):
                self.ik.workspace.check(p)
        phi_u = azimuth_rad(u)
        # Two grasp sides (hand yaw = handle azimuth -+ 90 deg), each on its admissible branches.
        cands: list[_Candidate] = []
        errors: list[str] = []
        for side in (+1.0, -1.0):
            yaw = phi_u + side * math.pi / 2.0
            try:  # the grip's y axis is side * u: a tilt of side * lean leans the hand out along u
                sols = self._solve_branches(p_pre, yaw, q_now, side * lean_rad)
            except TargetUnreachable as exc:
                errors.append(str(exc))
                continue
            for sol in sols:
                cands.append(_Candidate(sol, self._branch_score(sol, yaw, side, p_pre, place_hint_world_m)))
        if not cands:
            raise TargetUnreachable("; ".join(errors))
        best = max(cands, key=lambda c: (c.score, -abs(c.ik.q[-1] - q_now[-1])))
        res.ik.append(best.ik)
        R = best.ik.target_R_world_grip
        q_pre = best.ik.q
        q_grasp = self._chain(p_grasp, R, q_pre, res)
        q_lift = self._chain(p_lift, R, q_grasp, res)
        tilt = 0.0 if lean_rad == 0.0 else math.atan2(-R[2, 1], -R[2, 2])  # about the grip x axis, from R
        return PickPlan(center=center, u=u, p_grasp=p_grasp, R=R, q_pre=q_pre, q_grasp=q_grasp, q_lift=q_lift,
                        tilt_rad=tilt, q_start_rad=np.array(q_now, dtype=float), ik=tuple(res.ik[n_solved:]))

    def pick(self, io: RobotIO, handle_world_m: np.ndarray, center_world_m: np.ndarray,
             grasp_offset_m: float, hook: StepHook | None = None,
             place_hint_world_m: np.ndarray | None = None, approach: PickApproach | None = None) -> PrimitiveResult:
        """Grasp an object by its handle and lift it.

        Args:
            io: the robot's sensors and actuators (the physics is stepped through it).
            handle_world_m / center_world_m: (3,) perceived handle and object-centre keypoints, world, m.
            grasp_offset_m: how far beyond the handle keypoint along centre -> handle to grasp, m.
            hook: step hook, see :mod:`controllers.tracking`.
            place_hint_world_m: (3,) roughly where the object will be placed, used only to choose
                the wrist branch (default: assume the base yaw at placing equals the grasp's).
            approach: the lean, the descents and the least pre-grasp height (default :class:`PickApproach`:
                straight down, ruckig's moves).

        Returns:
            A :class:`PrimitiveResult` with ``grasp`` set on success. On a missed grasp
            (``error`` a :class:`GraspFailed`) the gripper is reopened and raised back to the
            pre-grasp pose, ready for a retry with fresh keypoints.
        """
        cfg = self.config
        r = self.robot
        approach = approach if approach is not None else PickApproach()
        straight_descent = approach.straight_descent

        def body(res: PrimitiveResult) -> None:
            q_now, plan = io.arm_q_rad(), approach.plan
            if plan is not None and np.array_equal(plan.q_start_rad, q_now):
                res.ik.extend(plan.ik)  # the caller's chosen plan, solved from here already
            else:
                plan = self.plan_pick(q_now, handle_world_m, center_world_m, grasp_offset_m,
                                      place_hint_world_m, res, approach.lean_rad, approach.pre_grasp_min_z_m)
            center, u, q_pre, q_grasp, q_lift = plan.center, plan.u, plan.q_pre, plan.q_grasp, plan.q_lift

            self._move(io, q_pre, r.open_ctrl, hook, res)
            self._move(io, q_grasp, r.open_ctrl, hook, res, straight_descent)
            force_open_N = io.wrist_force_N()
            self._hold(io, q_grasp, cfg.close_s, r.closed_ctrl, hook, res)
            state = check_grasp(io, self.grasp_config)
            res.grasp_state = state
            if not state.grasped:
                self._hold(io, q_grasp, cfg.open_s, r.open_ctrl, hook, res)
                self._move(io, q_pre, r.open_ctrl, hook, res, straight_descent)
                raise GraspFailed(state.reason)
            p_grip, R_grip = io.grip_pose()
            self._move(io, q_lift, r.closed_ctrl, hook, res, straight_descent)
            state = check_grasp(io, self.grasp_config)
            res.grasp_state = state
            if not state.grasped:
                raise GraspFailed(f"object lost while lifting: {state.reason}")
            load = float(np.linalg.norm(io.wrist_force_N() - force_open_N))
            res.grasp = GraspRecord(center_grip_m=R_grip.T @ (center - p_grip), handle_dir_grip=R_grip.T @ u,
                                    opening_m=state.opening_m, tilt_rad=plan.tilt_rad, q_grasp_rad=q_grasp.copy(),
                                    q_pre_rad=q_pre.copy(), grip_world_m=p_grip, wrist_load_N=load)

        return self._run("pick", io, body)

    def _branch_score(self, sol: IKResult, yaw: float, side: float, p_pre: np.ndarray,
                      place_hint_world_m: np.ndarray | None) -> float:
        """min(q7 margin at the grasp, best q7 margin at the predicted placing yaw)."""
        q7 = float(sol.q[-1])
        m_pick = limit_margin_rad(q7, self._q7_lo, self._q7_hi)
        # The handle direction in the grip frame is fixed by the side: its azimuth there is side * 90 deg.
        yaw_place = self.config.place_handle_yaw_world_rad + side * math.pi / 2.0
        d_q1 = 0.0 if place_hint_world_m is None else wrap_pi(self._az(place_hint_world_m) - self._az(p_pre))
        q7_place = q7 + d_q1 - wrap_pi(yaw_place - yaw)
        m_place = max((limit_margin_rad(q, self._q7_lo, self._q7_hi)
                       for q in branches_rad(q7_place, self._q7_lo, self._q7_hi)), default=-math.inf)
        return min(m_pick, m_place)

    def plan_place(self, q_now: np.ndarray, peg_top_world_m: np.ndarray, grasp: GraspRecord,
                   target_yaw_rad: float = 0.0, yaw_period_rad: float | None = None,
                   res: PrimitiveResult | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The joint configurations of :meth:`place` from ``q_now``: above the peg, at the release, retreated
        (IK only, nothing moves).

        Raises:
            InvalidTarget / WorkspaceViolation: a target that makes no place.
            TargetUnreachable: no hand turn has an IK solution at every waypoint.
        """
        cfg = self.config
        res = res if res is not None else PrimitiveResult("place")
        peg = _finite3(peg_top_world_m, "peg-top keypoint")
        if grasp is None or not np.all(np.isfinite(grasp.center_grip_m)):
            raise InvalidTarget("place needs the GraspRecord of a successful pick")
        if not math.isfinite(target_yaw_rad):
            raise InvalidTarget(f"peg yaw {target_yaw_rad!r} is not finite")
        a = azimuth_rad(grasp.handle_dir_grip)
        c_grip = np.asarray(grasp.center_grip_m, dtype=float)
        errors: list[str] = []
        for turn in place_turns_rad(target_yaw_rad, yaw_period_rad):
            yaw = cfg.place_handle_yaw_world_rad + a + turn
            R = R_world_grip_tilted(yaw, grasp.tilt_rad)
            c_above = peg + np.array([0.0, 0.0, cfg.peg_clearance_m])
            c_release = peg - np.array([0.0, 0.0, cfg.release_depth_m])
            p_above = c_above - R @ c_grip
            p_release = c_release - R @ c_grip
            p_retreat = p_release + np.array([0.0, 0.0, cfg.retreat_height_m + cfg.release_depth_m])
            if self.ik.workspace is not None:
                for p in (p_above, p_release, p_retreat):
                    self.ik.workspace.check(p)
            trial = PrimitiveResult("place")
            try:
                sols = self._solve_branches(p_above, yaw, q_now, grasp.tilt_rad)
                best = min(sols, key=lambda sol: abs(sol.q[-1] - q_now[-1]))
                trial.ik.append(best)
                q_release = self._chain(p_release, R, best.q, trial)
                q_retreat = self._chain(p_retreat, R, q_release, trial)
            except TargetUnreachable as exc:
                errors.append(str(exc))
                continue
            res.ik.extend(trial.ik)
            return best.q, q_release, q_retreat
        raise TargetUnreachable("; ".join(errors))

    def place(self, io: RobotIO, peg_top_world_m: np.ndarray, grasp: GraspRecord,
              hook: StepHook | None = None,
              target_yaw_rad: float = 0.0, yaw_period_rad: float | None = None,
              straight_descent: bool = False) -> PrimitiveResult:
        """Put the held object's centre over the peg, lower it down the peg, release, retreat.

        The handle points at ``place_handle_yaw_world_rad`` turned by the peg's yaw. A peg the object fits
        on turned by ``yaw_period_rad`` (a square peg: pi / 2) is also tried at those turns, nearest first,
        when the first has no IK solution (a peg far out, where the wrist cannot turn so far).

        Above the peg the grip is checked again: an object that slipped out on the way raises
        :class:`GraspFailed` (the hand still closed, ready for a fresh pick).

        Args:
            io: the robot's sensors and actuators.
            peg_top_world_m: (3,) perceived peg-top keypoint, world, m.
            grasp: the :class:`GraspRecord` of the pick that holds the object.
            hook: step hook.
            target_yaw_rad: the peg's perceived yaw about world z (0: as robosuite places it).
            yaw_period_rad: the turn that leaves the peg as it was (None: the object goes on at one yaw only).
            straight_descent: the moves down to the release and up from it follow the straight joint-space line.
        """
        cfg = self.config
        r = self.robot

        def body(res: PrimitiveResult) -> None:
            q_above, q_release, q_retreat = self.plan_place(io.arm_q_rad(), peg_top_world_m, grasp, target_yaw_rad,
                                                            yaw_period_rad, res)

            self._move(io, q_above, r.closed_ctrl, hook, res)
            # Still holding it? An object that slipped out on the way is picked again, not placed blind.
            state = check_grasp(io, self.grasp_config)
            if not state.grasped:
                res.grasp_state = state
                raise GraspFailed(f"object lost on the way to the place: {state.reason}")
            self._move(io, q_release, r.closed_ctrl, hook, res, straight_descent)
            self._hold(io, q_release, cfg.open_s, r.open_ctrl, hook, res)
            self._move(io, q_retreat, r.open_ctrl, hook, res, straight_descent)

        return self._run("place", io, body)

    def put_back(self, io: RobotIO, grasp: GraspRecord, hook: StepHook | None = None) -> PrimitiveResult:
        """Put the held object down where it was picked: straight back down to the arm's configuration at the
        grasp, open, and up to the pre-grasp (the object was lifted straight up, so it lands where it stood).

        Raises nothing: a record without the grasp's configuration fails the result (``InvalidTarget``).
        """
        cfg = self.config
        r = self.robot

        def body(res: PrimitiveResult) -> None:
            if grasp.q_grasp_rad is None or grasp.q_pre_rad is None:
                raise InvalidTarget("put_back needs the GraspRecord of a pick that moved the arm")
            self._move(io, grasp.q_grasp_rad, r.closed_ctrl, hook, res, straight=True)
            self._hold(io, grasp.q_grasp_rad, cfg.open_s, r.open_ctrl, hook, res)
            self._move(io, grasp.q_pre_rad, r.open_ctrl, hook, res, straight=True)

        return self._run("put_back", io, body)


# The grasp geometry and the results are defined beside this module and importable from here too.
__all__ = [
    "TWO_PI", "GraspRecord", "MotionPrimitives", "PickApproach", "PickPlan", "PrimitiveConfig", "PrimitiveResult",
    "R_world_grip_tilted", "R_world_grip_topdown", "azimuth_rad", "branches_rad", "fingertip_depth_tilted_m",
    "grasp_point_world_m", "grip_yaw_rad", "limit_margin_rad", "place_turns_rad", "wrap_pi",
]
