"""The primitives a task's sub-tasks may name, found by name.

``ACTIONS`` is the one table: a sub-task's ``primitive`` field in the task
data names an entry. A new motion is one new module here and one row.
"""

from __future__ import annotations

from hsim.actions.base import Action, ActionContext, ActionOutcome
from hsim.actions.pick import Pick
from hsim.actions.place import Place

ACTIONS: dict[str, Action] = {a.name: a for a in (Pick(), Place())}


def action(name: str) -> Action:
    """The action a sub-task's ``primitive`` names (KeyError for an unknown one; the task check refuses those)."""
    return ACTIONS[name]


__all__ = ["ACTIONS", "Action", "ActionContext", "ActionOutcome", "action"]
