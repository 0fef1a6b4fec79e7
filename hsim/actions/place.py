"""The ``place`` primitive: carry the held object over a target keypoint (a peg top), lower it, release.

Keypoints: the target point, and optionally a second keypoint on the target's body that gives its yaw
(a square peg's top corner). The yaw is the second point's azimuth about the first, less its azimuth in
the body frame, taken modulo the turn the second keypoint's ``symmetry_order`` declares (a square: 90
degrees), since perception may name any of its symmetric copies. The target keypoint's own
``symmetry_order`` says at which turns the object fits on it (a square peg 4, a round one any: 8 tried);
1 (the default) places at the one yaw. The sub-task's ``target_offset_m`` moves the release point off the
target keypoint (a drop into a bin quadrant, seen at the bin's divider crossing). Uses the grasp record of
the pick that holds the object. An object that slipped out of the hand on the way (the fingers closed on
nothing above the peg) is a retryable miss: the loop looks again and picks it anew.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import ClassVar

import numpy as np

from hsim.actions.base import ActionBase, ActionContext, ActionKind, ActionOutcome, ObjectState, failed
from hsim.failures import FailureKind
from hsim.world.task import KeypointSpec, Task


def symmetric_yaw_rad(center_world_m: np.ndarray, point_world_m: np.ndarray, body_angle_rad: float,
                      symmetry_order: int) -> float:
    """The yaw of a body about world z from two of its keypoints, in [-pi / n, pi / n) for n-fold symmetry.

    Args:
        center_world_m / point_world_m: (3,) the body's centre keypoint and one off its axis, world, m.
        body_angle_rad: the second keypoint's azimuth about the first in the body's own frame.
        symmetry_order: the body looks the same turned by 2 pi / n (1: no symmetry).
    """
    d = np.asarray(point_world_m, dtype=float)[:2] - np.asarray(center_world_m, dtype=float)[:2]
    period = 2.0 * math.pi / max(1, symmetry_order)
    yaw = math.atan2(d[1], d[0]) - body_angle_rad
    return (yaw + period / 2.0) % period - period / 2.0


def body_angle_rad(center: KeypointSpec, point: KeypointSpec) -> float:
    """Azimuth of ``point`` about ``center`` in their body's frame (both given as body offsets)."""
    return math.atan2(point.offset_m[1] - center.offset_m[1], point.offset_m[0] - center.offset_m[0])


def target_yaw_and_period(task: Task, names: tuple[str, ...],
                          points: Mapping[str, np.ndarray]) -> tuple[float, float | None]:
    """A place's target yaw (from its optional second keypoint, else 0) and the turn it fits at (None: one
    yaw only), from the sub-task's keypoint ``names`` and their world points."""
    target = task.keypoints[task.keypoint_index(names[0])]
    yaw = 0.0
    if len(names) > 1:
        point = task.keypoints[task.keypoint_index(names[1])]
        yaw = symmetric_yaw_rad(points[names[0]], points[names[1]], body_angle_rad(target, point),
                                point.symmetry_order)
    period = None if target.symmetry_order <= 1 else 2.0 * math.pi / target.symmetry_order
    return yaw, period


class Place(ActionBase):
    name: ClassVar[str] = "place"
    kind: ClassVar[ActionKind] = ActionKind.PLACE
    requires: ClassVar[ObjectState] = ObjectState.HELD
    needs_empty_hand: ClassVar[bool] = False
    leaves: ClassVar[ObjectState] = ObjectState.PLACED
    park_after: ClassVar[bool] = True
    keypoints: ClassVar[int] = 1
    optional_keypoints: ClassVar[int] = 1  # the target's yaw
    takes_target_offset: ClassVar[bool] = True  # a drop released over a quadrant, seen at the bin's dividers
    transporter_roles: ClassVar[tuple[int, ...]] = (2,)  # the place point (the baseline reads no yaw)

    def run(self, ctx: ActionContext) -> ActionOutcome:
        names = ctx.subtask.keypoints
        peg = ctx.subtask.target_world_m(ctx.targets[names[0]])
        yaw, period = target_yaw_and_period(ctx.task, names, {n: ctx.targets[n] for n in names})
        res = ctx.run_primitive("place", lambda: ctx.primitives.place(
            ctx.io, peg, ctx.grasp, hook=ctx.hook, target_yaw_rad=yaw,
            yaw_period_rad=period, straight_descent=ctx.clearance is not None), peg)
        if not res.success:  # a grasp lost on the way is retried: pick it again
            return failed(res, FailureKind.PLACE_FAILED, "place failed", "place")
        return ActionOutcome(res)
