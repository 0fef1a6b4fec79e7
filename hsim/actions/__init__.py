"""The primitives a task's sub-tasks may name, found by name.

``ACTIONS`` is the one table: a sub-task's ``primitive`` field in the task
data names an entry. A new motion is one new module here and one row.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from hsim.actions.base import Action, ActionContext, ActionKind, ActionOutcome, ObjectState
from hsim.actions.pick import Pick
from hsim.actions.pick_upright import PickUpright
from hsim.actions.place import Place

if TYPE_CHECKING:
    from hsim.world.task import SubtaskSpec, Task

ACTIONS: dict[str, Action] = {a.name: a for a in (Pick(), PickUpright(), Place())}


def action(name: str) -> Action:
    """The action a sub-task's ``primitive`` names (KeyError for an unknown one; :mod:`hsim.scene.validation`
    refuses those when the scene loads)."""
    return ACTIONS[name]


def next_place(task: Task, i: int) -> SubtaskSpec | None:
    """The first place after sub-task ``i`` of the same object (None: there is none)."""
    obj = task.subtasks[i].object
    return next((s for s in task.subtasks[i + 1:] if s.object == obj and ACTIONS[s.primitive].kind is ActionKind.PLACE),
                None)


def transporter_roles(subtask: SubtaskSpec) -> tuple[int, ...]:
    """The Transporter baseline's role channel of each of the sub-task's keypoints, in keypoint order, as its
    primitive declares them (ValueError where the primitive has fewer roles than the sub-task keypoints)."""
    roles = ACTIONS[subtask.primitive].transporter_roles
    if len(subtask.keypoints) > len(roles):
        raise ValueError(f"the Transporter baseline has no roles for a {subtask.primitive!r} with "
                         f"{len(subtask.keypoints)} keypoints")
    return roles[:len(subtask.keypoints)]


__all__ = ["ACTIONS", "Action", "ActionContext", "ActionKind", "ActionOutcome", "ObjectState", "action",
           "next_place", "transporter_roles"]
