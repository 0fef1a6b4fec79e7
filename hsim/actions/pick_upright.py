"""The ``pick_upright`` primitive: grasp an upright body of revolution (a can) from above, at one keypoint.

Keypoint: the grasp point on the body's axis, under its top (a keypoint on a plane, as a nut's centre is).
A body of revolution has no yaw to perceive, so the fingers close across the axis at the azimuth
the arm prefers: the hand's closing direction is taken square to the line from the arm's base to the
object, on either side and wrist branch as :meth:`controllers.MotionPrimitives.pick` chooses, for the
place that follows. Where another object stands close by along that direction (a second cube), the
closing direction turns by 45-degree steps to the one whose open fingers keep the farthest from the
other objects' keypoints as this decision sees them (:func:`clear_closing_turn_rad`). A cube grasped so
is held across two faces or two edges; both hold (docs/tasks/stack.md). The grasp record is the
same as a handle pick's, so ``place`` carries it on unchanged.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, ClassVar

import numpy as np

from controllers import MotionPrimitives
from controllers.pick_choice import PickSearch, PlaceGoal, choose_pick

from hsim.actions.base import ActionBase, ActionContext, ActionKind, ActionOutcome, ObjectState, failed
from hsim.actions.pick import grasp_fields, place_hint
from hsim.failures import FailureKind

if TYPE_CHECKING:
    from controllers.clearance import HandClearance
    from hsim.world.task import ObjectSpec

#: How far the stand-in handle point lies from the axis (the pick needs a direction; it grasps back on the axis).
AXIS_ARM_M = 0.025
#: How far each open fingertip lies from the grasp axis (the Panda hand open: ~4 cm, and the pad).
FINGER_REACH_M = 0.045
#: The closing direction turns only where a fingertip would come closer than this to another object's keypoint.
FINGER_CLEAR_M = 0.065
#: The turns of the closing direction tried (a parallel hand repeats after half a turn).
CLOSING_TURNS_RAD = tuple(k * math.pi / 4.0 for k in range(4))


def _rotate_xy(v: np.ndarray, angle_rad: float) -> np.ndarray:
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return np.array([c * v[0] - s * v[1], s * v[0] + c * v[1], 0.0])


def fingertip_clearance_m(axis_world_m: np.ndarray, closing_dir: np.ndarray, obstacles_xy_m: np.ndarray) -> float:
    """The least horizontal distance from either open fingertip (``FINGER_REACH_M`` either side of the axis
    along the unit ``closing_dir``) to the obstacle points ((N, 2) world m; inf with none)."""
    if len(obstacles_xy_m) == 0:
        return math.inf
    tips = np.asarray(axis_world_m, dtype=float)[:2] + np.outer([1.0, -1.0], FINGER_REACH_M * closing_dir[:2])
    return float(np.min(np.linalg.norm(tips[:, None, :] - obstacles_xy_m[None, :, :], axis=2)))


def clear_closing_turn_rad(axis_world_m: np.ndarray, closing_dir: np.ndarray, obstacles_xy_m: np.ndarray) -> float:
    """The turn of ``closing_dir`` (one of ``CLOSING_TURNS_RAD``) for the grasp: none where the fingertips keep
    ``FINGER_CLEAR_M`` from every obstacle point, else the turn that keeps them the farthest (a pure function)."""
    if fingertip_clearance_m(axis_world_m, closing_dir, obstacles_xy_m) >= FINGER_CLEAR_M:
        return 0.0
    return max(CLOSING_TURNS_RAD, key=lambda t: fingertip_clearance_m(axis_world_m, _rotate_xy(closing_dir, t),
                                                                      obstacles_xy_m))


def radial_xy(primitives: MotionPrimitives, point_world_m: np.ndarray) -> np.ndarray:
    """The unit horizontal direction (3,) from the arm's base to ``point_world_m``."""
    radial = np.append(np.asarray(point_world_m[:2], dtype=float) - primitives.base_xy_world_m, 0.0)
    return radial / max(float(np.linalg.norm(radial)), 1e-9)


def other_objects_xy_m(ctx: ActionContext) -> np.ndarray:
    """(N, 2) world m: the keypoints of the task's other objects that this decision sees."""
    bodies = {o.body for o in ctx.task.objects if o.name != ctx.obj.name}
    names = tuple(k.name for k in ctx.task.keypoints if k.body in bodies)
    if not names:
        return np.zeros((0, 2))
    t = ctx.back_project(names)
    return np.array([p[:2] for p, ok in zip(t.pos_world_m, t.valid) if ok]).reshape(-1, 2)


class PickUpright(ActionBase):
    name: ClassVar[str] = "pick_upright"
    kind: ClassVar[ActionKind] = ActionKind.PICK
    requires: ClassVar[ObjectState] = ObjectState.FREE
    needs_empty_hand: ClassVar[bool] = True
    leaves: ClassVar[ObjectState] = ObjectState.HELD
    park_after: ClassVar[bool] = False
    keypoints: ClassVar[int] = 1
    transporter_roles: ClassVar[tuple[int, ...]] = (0,)  # the pick point

    def plan_reach(self, primitives: MotionPrimitives, q_rad: np.ndarray, points_world_m: list[np.ndarray],
                   obj: ObjectSpec, goal: PlaceGoal | None, clearance: HandClearance | None) -> None:
        """Straight down, the fingers square to the line from the arm's base, as :meth:`run` grasps where no
        other object stands close by."""
        (axis_point,) = points_world_m
        handle = axis_point + AXIS_ARM_M * radial_xy(primitives, axis_point)
        choose_pick(primitives, q_rad, handle, axis_point, -AXIS_ARM_M, goal, clearance,
                    PickSearch(leans_rad=(0.0,), straight_descent=False))

    def run(self, ctx: ActionContext) -> ActionOutcome:
        st = ctx.subtask
        axis_point = ctx.targets[st.keypoints[0]]
        hint, _goal = place_hint(ctx)
        radial = radial_xy(ctx.primitives, axis_point)
        closing = _rotate_xy(radial, math.pi / 2.0)  # the fingers close across the handle direction
        radial = _rotate_xy(radial, clear_closing_turn_rad(axis_point, closing, other_objects_xy_m(ctx)))
        handle = axis_point + AXIS_ARM_M * radial  # grasped AXIS_ARM_M back from it: on the axis
        res = ctx.run_primitive("pick", lambda: ctx.primitives.pick(
            ctx.io, handle, axis_point, -AXIS_ARM_M, hook=ctx.hook,
            place_hint_world_m=hint), axis_point)
        ctx.event("grasp", object=st.object, success=res.success, reason=res.failure, lean_deg=0.0,
                  **grasp_fields(res))
        if res.success and res.grasp is not None:
            return ActionOutcome(res, grasp=res.grasp)
        return failed(res, FailureKind.PICK_FAILED, "pick failed", "grasp failed")
