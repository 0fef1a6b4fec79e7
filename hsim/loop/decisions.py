"""What the loop does to a policy's decision before acting on it, from the robot's own record.

- :func:`gate_decision` (``RunConfig.gate_by_grasp``): among the sub-tasks
  that can run given what the robot holds, the most probable one by the
  policy's class probabilities; "done" only once the robot has placed every
  object (a pick of an object it placed stays possible: a nut knocked off its
  peg is seen and picked again).
- :func:`order_decision` (``RunConfig.follow_task_order``): the sub-task from
  the task's order, the policy's keypoint pixels kept.

Both read :mod:`hsim.actions.order` on the robot's own record
(:func:`~hsim.actions.order.record_states`), never the simulator.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from hsim.actions.order import next_subtask, possible_classes, record_states
from hsim.world.task import Task
from perception.policies.policy import DONE, Decision


def gate_decision(decision: Decision, task: Task, held_object: str | None,
                  placed_objects: tuple[str, ...] = ()) -> Decision:
    """The most probable sub-task the robot can do given what it holds and what it has placed.

    "Done" is possible only while the hand is empty and every object is in
    ``placed_objects`` (a policy that sees a finished scene too early, say a nut
    beside a peg, is overruled by the robot's record of the places it made).
    Decisions without class probabilities (the oracle's) pass unchanged.
    """
    if decision.class_probs is None:
        return decision
    n = len(task.subtasks)
    possible = possible_classes(task, record_states(task, held_object))
    possible[n] &= {o.name for o in task.objects} <= set(placed_objects)
    probs = np.where(possible, decision.class_probs, 0.0)
    c = int(np.argmax(probs))
    if c == (n if decision.subtask is None else decision.subtask):
        return decision
    confidence = float(probs[c] / max(probs.sum(), 1e-12))
    if c == n:
        return replace(decision, subtask=None, subtask_name=DONE, confidence=confidence)
    return replace(decision, subtask=c, subtask_name=task.subtasks[c].name, confidence=confidence)


def order_decision(decision: Decision, task: Task, held_object: str | None,
                   placed_objects: tuple[str, ...]) -> Decision:
    """The decision with its sub-task replaced by the task's order.

    The keypoint pixels stay the policy's; the confidence becomes 1 (the
    order is certain) and a heatmap of another channel is dropped.
    """
    c = next_subtask(task, record_states(task, held_object, placed_objects))
    if c == decision.subtask:
        return replace(decision, confidence=1.0)
    if c is None:
        return replace(decision, subtask=None, subtask_name=DONE, confidence=1.0, heatmap=None)
    return replace(decision, subtask=c, subtask_name=task.subtasks[c].name, confidence=1.0, heatmap=None)
