"""How to pick an object so that its place can follow: straight down when the arm can, else leaning.

A top-down grasp of a handle fails in two ways on a wide reset: the object lies
beyond the arm's top-down reach, or the open hand, coming down across the handle,
would hit a peg beside it. Leaning the hand about its closing axis
(:meth:`controllers.MotionPrimitives.plan_pick`'s ``lean_rad``) keeps the pads
flat on the handle's sides and moves the wrist along the handle: towards the
robot for a far object, away from a peg for a blocked one. The place keeps the
lean (the object goes down level, as it was picked), so a lean is only chosen
when the place it leads to has an IK solution and a clear hand too.

:func:`choose_pick` tries :data:`LEANS_RAD` in order and returns the first whose
pick and place waypoints all solve and whose descents keep clear of the
obstacles; straight down comes first, so wherever it works nothing changes. The
descents are checked along the trajectories the primitives will track: with
``straight_descent`` (what a task with obstacles uses), the straight joint-space
line; without, ruckig's time-synchronised profiles, which bow the hand several
millimetres off that line.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from controllers.clearance import HandClearance
from controllers.errors import TargetUnreachable
from controllers.primitives import MotionPrimitives, PickPlan
from controllers.trajectory import plan as plan_trajectory

#: With obstacles, the pre-grasp's fingertips come this far above the highest obstacle, m.
ABOVE_OBSTACLES_M = 0.03

#: The hand's leans tried, in order, rad (positive: out along centre -> handle, the wrist above the handle's
#: end; negative: in, the wrist above the object).
LEANS_RAD: tuple[float, ...] = tuple(math.radians(d) for d in (0.0, 15.0, -15.0, 25.0, -25.0, 35.0, -35.0))


@dataclass(frozen=True, eq=False)
class PlaceGoal:
    """Where the picked object goes next (:meth:`controllers.MotionPrimitives.plan_place`'s target).

    Attributes:
        peg_top_world_m: (3,) the target keypoint, world m.
        yaw_rad: the target's yaw about world z.
        period_rad: the turn the target looks the same at (None: one yaw only).
    """

    peg_top_world_m: np.ndarray
    yaw_rad: float = 0.0
    period_rad: float | None = None


@dataclass(frozen=True, eq=False)
class PickChoice:
    """The pick chosen: its lean, its solved waypoints and the least pre-grasp height they used (None: the
    primitive's own)."""

    lean_rad: float
    plan: PickPlan
    pre_grasp_min_z_m: float | None = None


@dataclass(frozen=True)
class PickSearch:
    """Which picks :func:`choose_pick` tries, and along which trajectories it checks their descents.

    Attributes:
        leans_rad: the hand's leans tried, in order, rad (see :data:`LEANS_RAD`).
        straight_descent: the descents follow the straight joint-space line, as the primitives move with
            their ``straight_descent`` (what a task with obstacles uses); False: ruckig's profiles.
    """

    leans_rad: tuple[float, ...] = LEANS_RAD
    straight_descent: bool = True

    def __post_init__(self) -> None:
        object.__setattr__(self, "leans_rad", tuple(self.leans_rad))


def pre_grasp_min_z_m(primitives: MotionPrimitives, clearance: HandClearance | None) -> float | None:
    """How high a pre-grasp must be for the fingertips to pass :data:`ABOVE_OBSTACLES_M` over every obstacle
    where it now stands (None without obstacles): over the pegs, then straight down between them."""
    if clearance is None:
        return None
    return clearance.top_z_m() + ABOVE_OBSTACLES_M + primitives.config.fingertip_depth_m


def choose_pick(primitives: MotionPrimitives, q_now: np.ndarray, handle_world_m: np.ndarray,
                center_world_m: np.ndarray, grasp_offset_m: float, place: PlaceGoal | None = None,
                clearance: HandClearance | None = None, search: PickSearch | None = None) -> PickChoice:
    """The first lean of ``search.leans_rad`` whose pick (and, given ``place``, the place after it) solves at
    every waypoint and keeps the open hand clear of ``clearance``'s obstacles on its way there and down (from
    ``q_now`` to the pre-grasp as the primitives move between waypoints, and the descents as
    :meth:`~controllers.MotionPrimitives.pick` and :meth:`~controllers.MotionPrimitives.place` move with
    ``search.straight_descent``). ``search`` defaults to :class:`PickSearch` (every lean of
    :data:`LEANS_RAD`, straight descents).

    Raises:
        InvalidTarget / WorkspaceViolation: keypoints that make no grasp at all.
        TargetUnreachable: no lean works; the message gives each lean's reason.
    """
    search = search if search is not None else PickSearch()
    straight_descent = search.straight_descent
    hint = None if place is None else place.peg_top_world_m
    reasons: list[str] = []
    pre_z = pre_grasp_min_z_m(primitives, clearance)

    def hit(q_from: np.ndarray, q_to: np.ndarray, straight: bool) -> str | None:
        if clearance is None:
            return None
        path = plan_trajectory(q_from, q_to, primitives.trajectory_config, straight=straight)
        return clearance.hit_path(path.q_rad)

    for lean in search.leans_rad:
        label = "straight down" if lean == 0.0 else f"leaning {math.degrees(lean):+.0f} deg"
        try:
            plan = primitives.plan_pick(q_now, handle_world_m, center_world_m, grasp_offset_m, hint, lean_rad=lean,
                                        pre_grasp_min_z_m=pre_z)
        except TargetUnreachable as exc:
            reasons.append(f"{label}: no grasp ({_first(exc)})")
            continue
        blocked = hit(q_now, plan.q_pre, False)
        if blocked is not None:
            reasons.append(f"{label}: the hand would hit {blocked} on its way to the pre-grasp")
            continue
        blocked = hit(plan.q_pre, plan.q_grasp, straight_descent)
        if blocked is not None:
            reasons.append(f"{label}: the hand would hit {blocked} on the way down to the grasp")
            continue
        if place is not None:
            try:
                q_above, q_release, _ = primitives.plan_place(plan.q_lift, place.peg_top_world_m, plan.grasp_record(),
                                                              place.yaw_rad, place.period_rad)
            except TargetUnreachable as exc:
                reasons.append(f"{label}: no place ({_first(exc)})")
                continue
            blocked = hit(q_above, q_release, straight_descent)
            if blocked is not None:
                reasons.append(f"{label}: the hand would hit {blocked} on the way down to the release")
                continue
        return PickChoice(lean_rad=lean, plan=plan, pre_grasp_min_z_m=pre_z)
    raise TargetUnreachable("; ".join(reasons))


def _first(exc: Exception) -> str:
    return str(exc).split(";")[0].strip()[:160]


__all__ = ["ABOVE_OBSTACLES_M", "LEANS_RAD", "PickChoice", "PickSearch", "PlaceGoal", "choose_pick", "pre_grasp_min_z_m"]
