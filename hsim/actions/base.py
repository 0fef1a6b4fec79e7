"""What a sub-task's primitive is to the loop: its precondition, its effect, and how it runs.

An :class:`Action` turns a sub-task's back-projected keypoints into calls of
:class:`controllers.MotionPrimitives` and reports an :class:`ActionOutcome`.
Each action declares, as data, what it needs (its object's
:class:`ObjectState`, an empty hand or not) and what it leaves
behind; :mod:`hsim.actions.order` reads only that to know which sub-task is
ready. The loop never branches on a primitive's name.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from enum import Enum
from typing import TYPE_CHECKING, ClassVar, Protocol

import numpy as np

from hsim.failures import Failure, FailureKind
from hsim.world.task import ObjectState

if TYPE_CHECKING:
    from controllers import GraspRecord, MotionPrimitives, PrimitiveResult, RobotIO, StepHook
    from controllers.clearance import HandClearance
    from controllers.pick_choice import PlaceGoal
    from hsim.world.targets import Targets3D
    from hsim.world.task import ObjectSpec, SubtaskSpec, Task


class ActionKind(str, Enum):
    """What an action is to the sub-task order and to the checks that plan ahead: a pick takes a free object
    into the empty hand, a place puts the held object down at a target."""

    PICK = "pick"
    PLACE = "place"


@dataclass
class ActionContext:
    """What the loop hands an action for one sub-task.

    Everything here is what the robot knows: its own sensors and actuators (``io``), the decision's
    back-projected keypoints, its own record of the grasp. No simulation state: an action cannot read
    an object's pose or the contact list.

    Attributes:
        io: the robot's encoders, efforts, wrist sensor and actuators (the primitives step through it).
        primitives: the controllers' pick / place / move primitives.
        hook: the loop's step hook (logging, checks, time limit).
        task, subtask, obj: the task, the chosen sub-task and its object.
        targets: the sub-task's keypoints back-projected to world points.
        grasp: the robot's record of how it holds ``obj`` (None: not held).
        back_project: more keypoints of the same decision back-projected (e.g. a hint of where
            the object will go).
        run_primitive: runs one primitive call with the loop's logging and figures.
        event: logs an ``/hsim/event``.
        action_of: the action table's lookup, primitive name -> :class:`Action` (what another sub-task does).
        clearance: the task's fixtures (pegs) as obstacles a hand keeps clear of (None: the task has none).
    """

    io: RobotIO
    primitives: MotionPrimitives
    hook: StepHook
    task: Task
    subtask: SubtaskSpec
    obj: ObjectSpec
    targets: Targets3D
    grasp: GraspRecord | None
    back_project: Callable[[tuple[str, ...]], Targets3D]
    run_primitive: Callable[[str, Callable[[], PrimitiveResult], np.ndarray | None], PrimitiveResult]
    event: Callable[..., None]
    action_of: Callable[[str], Action]
    clearance: HandClearance | None = None


def failed(result: PrimitiveResult, kind: FailureKind, detail: str, grasp_detail: str) -> ActionOutcome:
    """The outcome of a failed primitive, from the controllers' typed error: a missed or lost grasp
    (:class:`controllers.GraspFailed`) is ``GRASP_FAILED``, retried with a fresh look (``grasp_detail: reason``);
    any other controller error is ``kind`` (``detail: reason``)."""
    from controllers import GraspFailed

    if isinstance(result.error, GraspFailed):
        return ActionOutcome(result, Failure(FailureKind.GRASP_FAILED, f"{grasp_detail}: {result.failure}"), retry=True)
    return ActionOutcome(result, Failure(kind, f"{detail}: {result.failure}"))


@dataclass(frozen=True)
class ActionOutcome:
    """How an action ended.

    Attributes:
        result: the primitive's result (None if it never ran).
        failure: None on success, else why.
        retry: the failure may be retried with a fresh look (e.g. a missed grasp).
        grasp: a pick's record of the new grasp.
    """

    result: PrimitiveResult | None
    failure: Failure | None = None
    retry: bool = False
    grasp: GraspRecord | None = None

    @property
    def success(self) -> bool:
        return self.failure is None


class Action(Protocol):
    """One kind of primitive, as the loop, the sub-task order and the checks that plan ahead see it.

    Attributes (declared data; nothing outside ``hsim/actions`` compares a primitive's name):
        name: what a sub-task's ``primitive`` says.
        kind: a pick or a place (:class:`ActionKind`).
        requires, needs_empty_hand, leaves, park_after: its precondition and effect (:mod:`hsim.actions.order`).
        keypoints, optional_keypoints: how many keypoints a sub-task gives it, and how many more it may.
        takes_target_offset: whether a sub-task's ``target_offset_m`` applies.
        transporter_roles: the Transporter baseline's role channel of each keypoint, in keypoint order
            (see ``perception.networks.baselines.TRANSPORTER_NUM_ROLES``); empty where the baseline has none.
    """

    name: ClassVar[str]
    kind: ClassVar[ActionKind]
    requires: ClassVar[ObjectState]
    needs_empty_hand: ClassVar[bool]
    leaves: ClassVar[ObjectState]
    park_after: ClassVar[bool]
    keypoints: ClassVar[int]
    optional_keypoints: ClassVar[int]
    takes_target_offset: ClassVar[bool]
    transporter_roles: ClassVar[tuple[int, ...]]

    def ready(self, state: ObjectState, holding: str | None) -> bool: ...

    def not_ready_reason(self, obj: str, holding: str | None) -> str: ...

    def run(self, ctx: ActionContext) -> ActionOutcome: ...

    def plan_reach(self, primitives: MotionPrimitives, q_rad: np.ndarray, points_world_m: list[np.ndarray],
                   obj: ObjectSpec, goal: PlaceGoal | None, clearance: HandClearance | None) -> None:
        """Raise ControllerError unless a pick of ``obj`` at these keypoints (world m, in the sub-task's order)
        from joints ``q_rad`` leads to ``goal``: the rejection test of wide resets (:mod:`hsim.actions.reach`) asks
        every pick. A place plans nothing."""


class ActionBase:
    """The precondition check every action shares (its data are the class attributes)."""

    name: ClassVar[str]
    requires: ClassVar[ObjectState]
    needs_empty_hand: ClassVar[bool]
    leaves: ClassVar[ObjectState]
    park_after: ClassVar[bool]
    keypoints: ClassVar[int]
    kind: ClassVar[ActionKind]
    optional_keypoints: ClassVar[int] = 0
    takes_target_offset: ClassVar[bool] = False  # whether a sub-task's target_offset_m applies
    transporter_roles: ClassVar[tuple[int, ...]] = ()

    def plan_reach(self, primitives: MotionPrimitives, q_rad: np.ndarray, points_world_m: list[np.ndarray],
                   obj: ObjectSpec, goal: PlaceGoal | None, clearance: HandClearance | None) -> None:
        return None

    def ready(self, state: ObjectState, holding: str | None) -> bool:
        return state is self.requires and (holding is None or not self.needs_empty_hand)

    def not_ready_reason(self, obj: str, holding: str | None) -> str:
        if self.needs_empty_hand and holding is not None:
            return f"{holding} is held"
        return f"{obj} is not {self.requires.value}"

    def __repr__(self) -> str:  # pragma: no cover - debugging aid
        return f"<action {self.name}>"

