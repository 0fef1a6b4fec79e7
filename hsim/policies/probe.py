"""The wrong-object probe: a policy wrapper that sends one pick to another object.

:class:`WrongObjectProbe` passes every decision of the policy it wraps through
unchanged but one: the first pick of ``meant``, whose keypoints it replaces
with those of ``other`` (in the order each object lists its keypoints). The
fingers then close on ``other`` while the robot's record says ``meant``: what
the look after the pick (:mod:`hsim.loop.held`) must notice from the camera.
``benchmarks/wrong_object_probe.py`` and the tests run it.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from hsim.world.task import Task
from perception.policies.policy import Decision, Observation, PerceptionPolicy


class WrongObjectProbe:
    """``inner`` with its first pick of ``meant`` aimed at ``other``'s keypoints.

    Attributes:
        swapped_at_s: the simulated time of the swapped decision (None: not yet).
    """

    def __init__(self, inner: PerceptionPolicy, task: Task, meant: str, other: str) -> None:
        self.inner = inner
        self.name = inner.name
        self.needs_segmentation = inner.needs_segmentation
        self.needs_rgb = getattr(inner, "needs_rgb", True)
        self.checkpoint_path = getattr(inner, "checkpoint_path", None)
        self._task = task
        self._meant = meant
        mine = [k for k, kp in enumerate(task.keypoints) if kp.body == task.object(meant).body]
        theirs = [k for k, kp in enumerate(task.keypoints) if kp.body == task.object(other).body]
        self._pairs = list(zip(mine, theirs))
        self.swapped_at_s: float | None = None

    def decide(self, observation: Observation) -> Decision:
        decision = self.inner.decide(observation)
        if self.swapped_at_s is not None or decision.subtask is None:
            return decision
        sub = self._task.subtasks[decision.subtask]
        if sub.object != self._meant or observation.held_object is not None:
            return decision
        self.swapped_at_s = observation.time_s
        uv = decision.keypoints_uv.copy()
        world = None if decision.keypoints_world_m is None else np.array(decision.keypoints_world_m, copy=True)
        for a, b in self._pairs:
            uv[a] = decision.keypoints_uv[b]
            if world is not None:
                world[a] = decision.keypoints_world_m[b]
        return replace(decision, keypoints_uv=uv, keypoints_world_m=world)
