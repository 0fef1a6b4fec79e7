"""robosuite's success rule for stacking one object on another (Stack: the small cube on the large one).

Each pair counts as placed when its object's body is more than ``min_lift_m`` above the table top and touches
the body it goes on (a contact between their geoms); the task succeeds when every pair is placed and no object
is grasped, robosuite's ``_check_grasp``: every finger pad touching it. That is robosuite's ``r_stack > 0``,
with no gripper-distance term. The pairs and the lift live in the task data (``success`` block of
``scenes/<task>.task.json``); this module is the only code that reads them.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, ClassVar

from hsim.errors import InvalidTask
from hsim.success.base import WorldPoints, finite, require

NAME = "robosuite_stack"


@dataclass(frozen=True)
class StackPair:
    """``object`` must end up lifted, resting on ``on`` (both task object names)."""

    object: str
    on: str


@dataclass(frozen=True)
class Stacked:
    """The rule with its constants.

    Attributes:
        pairs: one :class:`StackPair` per object to stack.
        min_lift_m: how far above the table top the object's body must be (robosuite: 0.04 m).
    """

    pairs: tuple[StackPair, ...]
    min_lift_m: float
    name: str = NAME
    needs_contacts: ClassVar[bool] = True

    @classmethod
    def from_dict(cls, raw: Mapping[str, Any], where: str) -> Stacked:
        pairs = []
        for i, p in enumerate(require(raw, "pairs", where)):
            w = f"{where}: pairs[{i}]"
            obj, on = str(require(p, "object", w)), str(require(p, "on", w))
            if obj == on:
                raise InvalidTask(f"{w}: an object cannot be stacked on itself ({obj!r})")
            pairs.append(StackPair(obj, on))
        if not pairs:
            raise InvalidTask(f"{where}: pairs must name at least one object")
        return cls(pairs=tuple(pairs), min_lift_m=finite(require(raw, "min_lift_m", where), f"{where}: min_lift_m",
                                                          positive=True))

    # -- what the rule reads ---------------------------------------------------------
    @property
    def objects(self) -> tuple[str, ...]:
        return tuple(dict.fromkeys(name for p in self.pairs for name in (p.object, p.on)))

    @property
    def target_bodies(self) -> tuple[str, ...]:
        """No static body: what an object goes on is another object (logged on /tf like every object)."""
        return ()

    # -- judging (pure functions of world positions and contacts) --------------------------
    def placed(self, world: WorldPoints, table_top_z_m: float) -> dict[str, bool]:
        """Object name -> lifted and touching what it goes on (held or not)."""
        return {p.object: bool(world.objects[p.object][2] > table_top_z_m + self.min_lift_m)
                and world.touching(world.object_bodies[p.object], world.object_bodies[p.on])
                for p in self.pairs}

    def judge(self, world: WorldPoints, table_top_z_m: float) -> dict[str, bool]:
        """Object name -> placed and not grasped (robosuite's ``r_stack > 0`` per object)."""
        return {obj: ok and not world.grasped(obj) for obj, ok in self.placed(world, table_top_z_m).items()}
