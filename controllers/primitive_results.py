"""What the pick / place primitives return: a :class:`PrimitiveResult` per motion, the :class:`GraspRecord` a
pick leaves for the place after it, and the solved waypoints of a pick (:class:`PickPlan`).

:class:`controllers.primitives.MotionPrimitives` makes them; callers read ``success`` and ``error`` (its type,
never its message) and hand a pick's ``grasp`` to the place.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from controllers.errors import ControllerError
from controllers.gripper import GraspState
from controllers.ik import IKResult
from controllers.tracking import TrackingResult


@dataclass(frozen=True, eq=False)
class GraspRecord:
    """What a pick learnt about the held object, from perceived keypoints at grasp time.

    Attributes:
        center_grip_m: (3,) perceived object centre in the grip-site frame, m.
        handle_dir_grip: (3,) unit centre -> handle direction in the grip-site frame.
        opening_m: finger opening after closing, m.
        tilt_rad: the hand's tilt about its closing axis at the grasp (:func:`R_world_grip_tilted`); a place
            keeps it, so the object goes down level as it was picked.
        q_grasp_rad / q_pre_rad: (n_arm,) the arm where the fingers closed and above it, rad (a put-back
            returns there); None for a record made without moving.
        grip_world_m: (3,) where the grip site was when the fingers closed, world m (forward kinematics).
        wrist_load_N: how much the wrist sensor's force changed from before the close to after the lift, N
            (the held object's weight, and more if it is caught on something; 0 without a sensor).
    """

    center_grip_m: np.ndarray
    handle_dir_grip: np.ndarray
    opening_m: float
    tilt_rad: float = 0.0
    q_grasp_rad: np.ndarray | None = None
    q_pre_rad: np.ndarray | None = None
    grip_world_m: np.ndarray | None = None
    wrist_load_N: float = 0.0


@dataclass(frozen=True, eq=False)
class PickPlan:
    """The waypoints of a pick, solved (:meth:`MotionPrimitives.plan_pick`).

    Attributes:
        center / u: (3,) the object's centre keypoint and the unit centre -> handle direction, world.
        p_grasp: (3,) where the grip site closes, world m.
        R: (3, 3) the hand's orientation.
        q_pre / q_grasp / q_lift: arm configurations above, at and after the grasp, rad.
        tilt_rad: the hand's tilt about its closing axis (0: straight down).
        q_start_rad: the arm configuration it was planned from (the IK's seed).
        ik: the IK solves that made it, in order (pre-grasp, grasp, lift).
    """

    center: np.ndarray
    u: np.ndarray
    p_grasp: np.ndarray
    R: np.ndarray
    q_pre: np.ndarray
    q_grasp: np.ndarray
    q_lift: np.ndarray
    tilt_rad: float = 0.0
    q_start_rad: np.ndarray | None = None
    ik: tuple[IKResult, ...] = ()

    def grasp_record(self) -> GraspRecord:
        """The record a pick on this plan would make, were the hand exactly at its target."""
        return GraspRecord(center_grip_m=self.R.T @ (self.center - self.p_grasp), handle_dir_grip=self.R.T @ self.u,
                           opening_m=0.0, tilt_rad=self.tilt_rad)


@dataclass(eq=False)
class PrimitiveResult:
    """Outcome of one primitive.

    Attributes:
        name: 'pick', 'place' or 'move_to_joints'.
        success: the motion completed (and, for pick, the grasp holds).
        failure: reason, None on success.
        error: the controller error behind ``failure`` (None on success); callers branch on its type
            (``isinstance(res.error, GraspFailed)``), never on its name.
        ik: the IK solve of every waypoint used (all converged when success; wrist-branch
            candidates that were not chosen are not listed).
        ruckig_wall_s: ruckig ``calculate`` wall time per segment, s.
        segment_durations_s: planned duration per segment, s.
        sim_s / wall_s: simulated / wall time of the primitive, s.
        tracking: accumulated tracking figures.
        grasp: pick only: what was grasped.
        grasp_state: the last grasp check.
    """

    name: str
    success: bool = False
    failure: str | None = None
    error: ControllerError | None = None
    ik: list[IKResult] = field(default_factory=list)
    ruckig_wall_s: list[float] = field(default_factory=list)
    segment_durations_s: list[float] = field(default_factory=list)
    sim_s: float = 0.0
    wall_s: float = 0.0
    tracking: TrackingResult = field(default_factory=TrackingResult)
    grasp: GraspRecord | None = None
    grasp_state: GraspState | None = None

    @property
    def failure_kind(self) -> str | None:
        """The class name of :attr:`error` (for logs and messages)."""
        return None if self.error is None else type(self.error).__name__

    @property
    def ik_wall_s(self) -> list[float]:
        """Wall time per IK target, s."""
        return [r.wall_s for r in self.ik]
