"""One episode's randomised reset: the layout's widened placement, the reset, then the drawn appearance.

``layout`` is the one kind that is not appearance: it widens the task's placement
ranges (:func:`widened_task`), a change of where :meth:`hsim.scene.Scene.reset` puts
the objects, never of how they move. :func:`reset_randomized` does the whole sequence.
"""

from __future__ import annotations

from dataclasses import replace
from typing import TYPE_CHECKING, Any, Protocol

import mujoco

from hsim.world.randomize.appearance import apply
from hsim.world.randomize.draw import AppearanceSample, LayoutSample, sample, sample_layout
from hsim.world.randomize.handles import RandomizationHandles
from hsim.world.randomize.spec import InvalidRandomization, RandomizationSpec

if TYPE_CHECKING:
    from hsim.world.task import Task


class ResettableScene(Protocol):
    """What an episode's randomised reset needs of a scene (:class:`hsim.scene.Scene`, a dataclass)."""

    task: Task
    model: mujoco.MjModel

    def reset(self, data: mujoco.MjData, seed: int) -> Any: ...

    def body_id(self, name: str) -> int: ...


def widened_task(task: Task, layout: LayoutSample | None) -> Task:
    """The task with its placement ranges widened on each side as drawn (unchanged for None)."""
    if layout is None:
        return task
    names = {o.name for o in task.objects}
    chosen = set(layout.objects) if layout.objects is not None else names
    unknown = sorted(chosen - names)
    if unknown:
        raise InvalidRandomization(f"layout names object {unknown[0]!r}, which the task lacks (objects: {sorted(names)})")
    wx, wy = layout.widen_x_m, layout.widen_y_m
    objects = tuple(
        replace(o, placement=replace(o.placement,
                                     x_range_m=(o.placement.x_range_m[0] - wx, o.placement.x_range_m[1] + wx),
                                     y_range_m=(o.placement.y_range_m[0] - wy, o.placement.y_range_m[1] + wy)))
        if o.name in chosen else o
        for o in task.objects)
    return replace(task, objects=objects)


def reset_randomized(scene: ResettableScene, data: mujoco.MjData, handles: RandomizationHandles,
                     randomization: RandomizationSpec, seed: int) -> tuple[AppearanceSample, Any]:
    """Reset an episode with its randomisation: widened placement, reset, draw, apply; (what was drawn, the placement).

    ``scene.model`` must be compiled from a spec :func:`prepare_spec` edited with
    ``randomization``. Clutter keeps clear of the bodies' positions after the reset.
    """
    ep_scene = replace(scene, task=widened_task(scene.task, sample_layout(randomization, seed)))
    placement = ep_scene.reset(data, seed)
    xy = None
    if randomization.clutter is not None:
        xy = {n: data.xpos[scene.body_id(n)][:2].copy() for n in randomization.clutter.keep_clear_of}
    drawn = sample(randomization, seed, xy)
    apply(scene.model, data, handles, drawn)
    return drawn, placement
