"""The ``place`` primitive: carry the held object over a target keypoint (a peg top), lower it, release.

Keypoints: the target point. Uses the grasp record of the pick that holds the object. An object that
slipped out of the hand on the way (the fingers closed on nothing above the peg) is a retryable miss:
the loop looks again and picks it anew.
"""

from __future__ import annotations

from typing import ClassVar

from hsim.actions.base import ActionBase, ActionContext, ActionOutcome
from hsim.failures import Failure, FailureKind
from hsim.actions.base import ObjectState


class Place(ActionBase):
    name: ClassVar[str] = "place"
    requires: ClassVar[ObjectState] = ObjectState.HELD
    needs_empty_hand: ClassVar[bool] = False
    leaves: ClassVar[ObjectState] = ObjectState.PLACED
    park_after: ClassVar[bool] = True
    keypoints: ClassVar[int] = 1

    def run(self, ctx: ActionContext) -> ActionOutcome:
        peg = ctx.targets[ctx.subtask.keypoints[0]]
        res = ctx.run_primitive("place", lambda: ctx.primitives.place(
            ctx.data, peg, ctx.grasp, object_body_id=ctx.object_body_id, hook=ctx.hook), peg)
        if not res.success and res.failure_kind == "GraspFailed":  # it slipped out on the way: pick it again
            return ActionOutcome(res, Failure(FailureKind.GRASP_FAILED, f"place: {res.failure}"), retry=True)
        if not res.success:
            return ActionOutcome(res, Failure(FailureKind.PLACE_FAILED, f"place failed: {res.failure}"))
        return ActionOutcome(res)
