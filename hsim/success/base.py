"""What every success rule shares: the world positions it judges, and parsing helpers."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from hsim.errors import InvalidTask


@dataclass(frozen=True)
class WorldPoints:
    """World positions a success rule reads (metres, world frame).

    Attributes:
        objects: task object name -> (3,) position of its body.
        bodies: body name -> (3,) position (the rule's target bodies).
        grip_world_m: (3,) position of the gripper's grip site.
        contacts: the body-name pairs (each sorted) with a contact between their geoms, as MuJoCo lists them
            (what robosuite's ``check_contact`` reads); filled for a rule that ``needs_contacts``.
        object_bodies: task object name -> its body's name.
        finger_bodies: the robot's finger pad bodies (robosuite's grasp test reads the pads).
    """

    objects: Mapping[str, np.ndarray]
    bodies: Mapping[str, np.ndarray]
    grip_world_m: np.ndarray
    contacts: frozenset[tuple[str, str]] = frozenset()
    object_bodies: Mapping[str, str] = field(default_factory=dict)
    finger_bodies: tuple[str, ...] = ()

    def touching(self, body_a: str, body_b: str) -> bool:
        """Whether the two bodies have a contact."""
        return (min(body_a, body_b), max(body_a, body_b)) in self.contacts

    def grasped(self, obj: str) -> bool:
        """robosuite's ``_check_grasp``: every finger pad touches the object."""
        body = self.object_bodies[obj]
        return bool(self.finger_bodies) and all(self.touching(f, body) for f in self.finger_bodies)


class SuccessRule(Protocol):
    """A task's success rule (one module per rule, found by name in :mod:`hsim.success`)."""

    name: str
    needs_contacts: bool  # the rule reads WorldPoints.contacts (the log alone is judged on a rebuilt state)

    @property
    def objects(self) -> tuple[str, ...]: ...

    @property
    def target_bodies(self) -> tuple[str, ...]: ...

    def placed(self, world: WorldPoints, table_top_z_m: float) -> dict[str, bool]: ...

    def judge(self, world: WorldPoints, table_top_z_m: float) -> dict[str, bool]: ...


def reach_constants(raw: Mapping[str, Any], where: str) -> dict[str, float]:
    """robosuite's gripper-clearance term's two constants from a ``success`` block: ``reach_scale_per_m`` and
    ``max_reach_reward``, both positive (InvalidTask naming a missing or bad one)."""
    return {k: finite(require(raw, k, where), f"{where}: {k}", positive=True)
            for k in ("reach_scale_per_m", "max_reach_reward")}


def gripper_clear(grip_world_m: np.ndarray, object_world_m: np.ndarray, scale_per_m: float,
                  max_reward: float) -> bool:
    """robosuite's reach term: ``1 - tanh(scale_per_m * d) < max_reward``, d the grip-object distance."""
    d = float(np.linalg.norm(np.asarray(grip_world_m, dtype=float) - np.asarray(object_world_m, dtype=float)))
    return 1.0 - math.tanh(scale_per_m * d) < max_reward


def clearance_for_reach_m(scale_per_m: float, max_reward: float) -> float:
    """The grip-object distance above which :func:`gripper_clear` holds, m."""
    return math.atanh(1.0 - max_reward) / scale_per_m


def require(raw: Mapping[str, Any], key: str, where: str) -> Any:
    if key not in raw:
        raise InvalidTask(f"{where}: missing field {key!r}")
    return raw[key]


def finite(value: Any, where: str, positive: bool = False) -> float:
    """``value`` as a finite float (positive if asked), else InvalidTask naming it."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise InvalidTask(f"{where} must be a number, got {value!r}") from None
    if not math.isfinite(v) or (positive and v <= 0):
        raise InvalidTask(f"{where} must be a {'positive ' if positive else ''}finite number, got {value!r}")
    return v
