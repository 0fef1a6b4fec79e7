"""Which sub-task comes next: the one rule the oracle, the task-order baseline, the grasp gate and
the diagnosis all read.

A sub-task is *ready* when its primitive's precondition holds for its object
(:mod:`hsim.actions`: a pick needs the object free and the hand empty, a place
needs the object held). The next sub-task is the first ready one in the task's
order; ``None`` means every object is where the task wants it (done).

The object states come from whoever asks: the simulator's ground truth (the
oracle and the diagnosis, :func:`hsim.world.truth.object_states`) or the robot's
own record of what its primitives reported (:func:`record_states`).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping

import numpy as np

from hsim.actions import action
from hsim.world.task import ObjectState
from hsim.world.task import SubtaskSpec, Task


def record_states(task: Task, holding: str | None, placed: Iterable[str] = ()) -> dict[str, ObjectState]:
    """Object states from the robot's own record: what its last good grasp holds, what it placed."""
    placed = set(placed)
    return {o.name: ObjectState.HELD if o.name == holding else
            ObjectState.PLACED if o.name in placed else ObjectState.FREE for o in task.objects}


def holding(states: Mapping[str, ObjectState]) -> str | None:
    """The object in the hand, or None."""
    return next((o for o, s in states.items() if s is ObjectState.HELD), None)


def is_ready(subtask: SubtaskSpec, states: Mapping[str, ObjectState]) -> bool:
    """Whether the sub-task's primitive can act on its object now."""
    return action(subtask.primitive).ready(states[subtask.object], holding(states))


def next_subtask(task: Task, states: Mapping[str, ObjectState]) -> int | None:
    """Index of the first ready sub-task in the task's order; None when none is (the task is done)."""
    for i, st in enumerate(task.subtasks):
        if is_ready(st, states):
            return i
    return None


def possible_classes(task: Task, states: Mapping[str, ObjectState]) -> np.ndarray:
    """(S + 1,) bool: which sub-tasks are ready, and (last) whether "done" is possible (nothing held)."""
    out = np.zeros(len(task.subtasks) + 1, dtype=bool)
    for i, st in enumerate(task.subtasks):
        out[i] = is_ready(st, states)
    out[-1] = holding(states) is None
    return out
