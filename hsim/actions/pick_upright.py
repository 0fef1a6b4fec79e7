"""The ``pick_upright`` primitive: grasp an upright body of revolution (a can) from above, at one keypoint.

Keypoint: the grasp point on the body's axis, under its top (a keypoint on a plane, as a nut's centre is).
A body of revolution has no yaw to perceive, so the fingers close across the axis at the azimuth
the arm prefers: the hand's closing direction is taken square to the line from the arm's base to the
object, on either side and wrist branch as :meth:`controllers.MotionPrimitives.pick` chooses, for the
place that follows. The grasp record is the same as a handle pick's, so ``place`` carries it on unchanged.
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from hsim.actions.base import ActionBase, ActionContext, ActionOutcome, ObjectState
from hsim.actions.pick import GRASP_FAILED, place_hint
from hsim.failures import Failure, FailureKind

#: How far the stand-in handle point lies from the axis (the pick needs a direction; it grasps back on the axis).
AXIS_ARM_M = 0.025


class PickUpright(ActionBase):
    name: ClassVar[str] = "pick_upright"
    requires: ClassVar[ObjectState] = ObjectState.FREE
    needs_empty_hand: ClassVar[bool] = True
    leaves: ClassVar[ObjectState] = ObjectState.HELD
    park_after: ClassVar[bool] = False
    keypoints: ClassVar[int] = 1

    def run(self, ctx: ActionContext) -> ActionOutcome:
        st = ctx.subtask
        axis_point = ctx.targets[st.keypoints[0]]
        hint, _goal = place_hint(ctx)
        base = ctx.primitives.base_xy_world_m
        radial = np.append(np.asarray(axis_point[:2], dtype=float) - base, 0.0)
        radial /= max(float(np.linalg.norm(radial)), 1e-9)
        handle = axis_point + AXIS_ARM_M * radial  # grasped AXIS_ARM_M back from it: on the axis
        res = ctx.run_primitive("pick", lambda: ctx.primitives.pick(
            ctx.data, handle, axis_point, -AXIS_ARM_M, object_body_id=ctx.object_body_id, hook=ctx.hook,
            place_hint_world_m=hint), axis_point)
        ctx.event("grasp", object=st.object, success=res.success, reason=res.failure, lean_deg=0.0)
        if res.success and res.grasp is not None:
            return ActionOutcome(res, grasp=res.grasp)
        if res.failure_kind == GRASP_FAILED:
            return ActionOutcome(res, Failure(FailureKind.GRASP_FAILED, f"grasp failed: {res.failure}"), retry=True)
        return ActionOutcome(res, Failure(FailureKind.PICK_FAILED, f"pick failed: {res.failure}"))
