"""The ``pick`` primitive: grasp an object by a handle keypoint, using its centre keypoint for the yaw.

Keypoints (in the sub-task's order): the handle, then the object's centre.
The hand goes straight down when it can; otherwise it leans
(:func:`controllers.pick_choice.choose_pick`), with the pegs where perception
sees them as the obstacles its hand keeps clear of and the place that follows
(the object's next sub-task, where it is seen) solved too. Where there are pegs
to keep clear of, the descents follow the straight joint-space line the check
assumed. A missed grasp is
retried with a fresh look; the grasp record (where the perceived centre sits in
the hand, and the hand's lean) is what a later place uses.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, ClassVar

import numpy as np

from controllers import ControllerError, MotionPrimitives, PrimitiveResult
from controllers.pick_choice import PickSearch, PlaceGoal, choose_pick, pre_grasp_min_z_m
from controllers.primitives import PickApproach
from hsim.actions.base import ActionBase, ActionContext, ActionKind, ActionOutcome, ObjectState, failed
from hsim.actions.place import target_yaw_and_period
from hsim.failures import FailureKind
from hsim.world.placement import yaw_quat_wxyz

if TYPE_CHECKING:
    from controllers.clearance import HandClearance
    from hsim.world.task import ObjectSpec


class Pick(ActionBase):
    name: ClassVar[str] = "pick"
    kind: ClassVar[ActionKind] = ActionKind.PICK
    requires: ClassVar[ObjectState] = ObjectState.FREE
    needs_empty_hand: ClassVar[bool] = True
    leaves: ClassVar[ObjectState] = ObjectState.HELD
    park_after: ClassVar[bool] = False
    keypoints: ClassVar[int] = 2
    transporter_roles: ClassVar[tuple[int, ...]] = (0, 1)  # the pick point, the centre that gives the yaw

    def plan_reach(self, primitives: MotionPrimitives, q_rad: np.ndarray, points_world_m: list[np.ndarray],
                   obj: ObjectSpec, goal: PlaceGoal | None, clearance: HandClearance | None) -> None:
        handle, center = points_world_m
        choose_pick(primitives, q_rad, handle, center, obj.grasp_offset_m, goal, clearance)

    def run(self, ctx: ActionContext) -> ActionOutcome:
        st, obj = ctx.subtask, ctx.obj
        handle, center = ctx.targets[st.keypoints[0]], ctx.targets[st.keypoints[1]]
        hint, goal = place_hint(ctx)
        approach = self._choose(ctx, handle, center, goal, hint)
        res = ctx.run_primitive("pick", lambda: ctx.primitives.pick(
            ctx.io, handle, center, obj.grasp_offset_m, hook=ctx.hook, place_hint_world_m=hint,
            approach=approach), handle)
        ctx.event("grasp", object=st.object, success=res.success, reason=res.failure, **grasp_fields(res),
                  lean_deg=round(math.degrees(approach.lean_rad), 1))
        if res.success and res.grasp is not None:
            return ActionOutcome(res, grasp=res.grasp)
        return failed(res, FailureKind.PICK_FAILED, "pick failed", "grasp failed")

    @staticmethod
    def _choose(ctx: ActionContext, handle: np.ndarray, center: np.ndarray, goal: PlaceGoal | None,
                hint: np.ndarray | None) -> PickApproach:
        """How the pick comes down: the lean, least pre-grasp height and solved waypoints
        :func:`~controllers.pick_choice.choose_pick` finds from here, with the pegs where this decision sees
        them (the plan is handed on where it was solved for the same place hint); straight down (over the pegs,
        if any) when it finds none, as the pick always went."""
        straight = ctx.clearance is not None
        if ctx.clearance is not None:
            ctx.clearance.set_poses(perceived_fixture_poses(ctx))
        try:
            choice = choose_pick(ctx.primitives, ctx.io.arm_q_rad(), handle, center,
                                 ctx.obj.grasp_offset_m, goal, ctx.clearance, PickSearch(straight_descent=straight))
        except ControllerError:
            return PickApproach(0.0, straight, pre_grasp_min_z_m(ctx.primitives, ctx.clearance))
        same_hint = (goal.peg_top_world_m if goal is not None else None) is hint
        return PickApproach(choice.lean_rad, straight, choice.pre_grasp_min_z_m, choice.plan if same_hint else None)


def grasp_fields(res: PrimitiveResult) -> dict[str, float]:
    """The ``grasp`` event's figures from the robot's own senses: the fingers' opening and the wrist's load."""
    out: dict[str, float] = {}
    if res.grasp_state is not None:
        out["opening_mm"] = round(res.grasp_state.opening_m * 1e3, 2)
    if res.grasp is not None:
        out["wrist_load_N"] = round(res.grasp.wrist_load_N, 4)
    return out


def place_hint(ctx: ActionContext) -> tuple[np.ndarray | None, PlaceGoal | None]:
    """Where the picked object will go: the first keypoint of the next sub-task of the same object, if this
    decision sees it (the wrist branch is chosen for it), and, when that sub-task is a place, its goal."""
    subtasks = ctx.task.subtasks
    i = subtasks.index(ctx.subtask)
    for st in subtasks[i + 1:]:
        if st.object == ctx.subtask.object:
            t = ctx.back_project(st.keypoints)
            if not t.all_valid:
                return None, None
            target = st.target_world_m(t.pos_world_m[0])
            if ctx.action_of(st.primitive).kind is not ActionKind.PLACE:
                return target, None
            yaw, period = target_yaw_and_period(ctx.task, st.keypoints, {n: t[n] for n in st.keypoints})
            return target, PlaceGoal(target, yaw, period)
    return None, None


def perceived_fixture_poses(ctx: ActionContext) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """The task's fixtures (pegs) where this decision sees them: body -> (origin (3,) world m, quaternion (4,)),
    from each fixture's first keypoint given as a body offset and the yaw of the place onto it (0 without a
    yaw keypoint, or unseen). A fixture whose keypoint is unseen is left out (it keeps its last pose)."""
    task = ctx.task
    out: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    for f in task.fixtures:
        kp = next((k for k in task.keypoints if k.body == f.body and k.site is None), None)
        if kp is None:
            continue
        t = ctx.back_project((kp.name,))
        if not t.all_valid:
            continue
        yaw = 0.0
        place = next((s for s in task.subtasks
                      if ctx.action_of(s.primitive).kind is ActionKind.PLACE and s.keypoints[0] == kp.name), None)
        if place is not None and len(place.keypoints) > 1:
            pts = ctx.back_project(place.keypoints)
            if pts.all_valid:
                yaw, _ = target_yaw_and_period(task, place.keypoints, {n: pts[n] for n in place.keypoints})
        c, s = math.cos(yaw), math.sin(yaw)
        off = np.asarray(kp.offset_m, dtype=float)
        origin = t.pos_world_m[0] - np.array([c * off[0] - s * off[1], s * off[0] + c * off[1], off[2]])
        out[f.body] = (origin, yaw_quat_wxyz(yaw))
    return out

