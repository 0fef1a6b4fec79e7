"""The ``pick`` primitive: grasp an object by a handle keypoint, using its centre keypoint for the yaw.

Keypoints (in the sub-task's order): the handle, then the object's centre.
A missed grasp is retried with a fresh look; the grasp record (where the
perceived centre sits in the hand) is what a later place uses.
"""

from __future__ import annotations

from typing import ClassVar

from hsim.actions.base import ActionBase, ActionContext, ActionOutcome
from hsim.failures import Failure, FailureKind
from hsim.actions.base import ObjectState

GRASP_FAILED = "GraspFailed"  # controllers' exception class name for a missed grasp


class Pick(ActionBase):
    name: ClassVar[str] = "pick"
    requires: ClassVar[ObjectState] = ObjectState.FREE
    needs_empty_hand: ClassVar[bool] = True
    leaves: ClassVar[ObjectState] = ObjectState.HELD
    park_after: ClassVar[bool] = False
    keypoints: ClassVar[int] = 2

    def run(self, ctx: ActionContext) -> ActionOutcome:
        st, obj = ctx.subtask, ctx.obj
        handle, center = ctx.targets[st.keypoints[0]], ctx.targets[st.keypoints[1]]
        hint = self._place_hint(ctx)
        res = ctx.run_primitive("pick", lambda: ctx.primitives.pick(
            ctx.data, handle, center, obj.grasp_offset_m, object_body_id=ctx.object_body_id, hook=ctx.hook,
            place_hint_world_m=hint), handle)
        ctx.event("grasp", object=st.object, success=res.success, reason=res.failure)
        if res.success and res.grasp is not None:
            return ActionOutcome(res, grasp=res.grasp)
        if res.failure_kind == GRASP_FAILED:
            return ActionOutcome(res, Failure(FailureKind.GRASP_FAILED, f"grasp failed: {res.failure}"), retry=True)
        return ActionOutcome(res, Failure(FailureKind.PICK_FAILED, f"pick failed: {res.failure}"))

    @staticmethod
    def _place_hint(ctx: ActionContext):  # noqa: ANN205
        """Where the object will go: the first keypoint of the next sub-task of the same object, if seen now
        (only used to choose the wrist branch)."""
        subtasks = ctx.task.subtasks
        i = subtasks.index(ctx.subtask)
        for st in subtasks[i + 1:]:
            if st.object == ctx.subtask.object:
                t = ctx.back_project(st.keypoints)
                return t.pos_world_m[0] if t.all_valid else None
        return None
