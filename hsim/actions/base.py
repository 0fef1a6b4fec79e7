"""What a sub-task's primitive is to the loop: its precondition, its effect, and how it runs.

An :class:`Action` turns a sub-task's back-projected keypoints into calls of
:class:`controllers.MotionPrimitives` and reports an :class:`ActionOutcome`.
Each action declares, as data, what it needs (its object's
:class:`ObjectState`, an empty hand or not) and what it leaves
behind; :mod:`hsim.order` reads only that to know which sub-task is
ready. The loop never branches on a primitive's name.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from enum import Enum
from typing import TYPE_CHECKING, ClassVar, Protocol

import numpy as np

from hsim.failures import Failure

if TYPE_CHECKING:
    from controllers import GraspRecord, MotionPrimitives, PrimitiveResult, RobotIO, StepHook
    from controllers.clearance import HandClearance
    from hsim.targets import Targets3D
    from hsim.task import ObjectSpec, SubtaskSpec, Task


class ObjectState(str, Enum):
    """Where a task object stands in the task: the state its sub-tasks' primitives require and leave."""

    FREE = "free"
    HELD = "held"
    PLACED = "placed"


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
    clearance: HandClearance | None = None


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
    """One kind of primitive, as the loop and the sub-task order see it."""

    name: ClassVar[str]
    requires: ClassVar[ObjectState]
    needs_empty_hand: ClassVar[bool]
    leaves: ClassVar[ObjectState]
    park_after: ClassVar[bool]
    keypoints: ClassVar[int]
    takes_target_offset: ClassVar[bool]

    def ready(self, state: ObjectState, holding: str | None) -> bool: ...

    def not_ready_reason(self, obj: str, holding: str | None) -> str: ...

    def run(self, ctx: ActionContext) -> ActionOutcome: ...


class ActionBase:
    """The precondition check every action shares (its data are the class attributes)."""

    name: ClassVar[str]
    requires: ClassVar[ObjectState]
    needs_empty_hand: ClassVar[bool]
    leaves: ClassVar[ObjectState]
    park_after: ClassVar[bool]
    keypoints: ClassVar[int]
    takes_target_offset: ClassVar[bool] = False  # whether a sub-task's target_offset_m applies

    def ready(self, state: ObjectState, holding: str | None) -> bool:
        return state is self.requires and (holding is None or not self.needs_empty_hand)

    def not_ready_reason(self, obj: str, holding: str | None) -> str:
        if self.needs_empty_hand and holding is not None:
            return f"{holding} is held"
        return f"{obj} is not {self.requires.value}"

    def __repr__(self) -> str:  # pragma: no cover - debugging aid
        return f"<action {self.name}>"

