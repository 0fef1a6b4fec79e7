"""What every success rule shares: the world positions it judges, and parsing helpers."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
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
    """

    objects: Mapping[str, np.ndarray]
    bodies: Mapping[str, np.ndarray]
    grip_world_m: np.ndarray


class SuccessRule(Protocol):
    """A task's success rule (one module per rule, found by name in :mod:`hsim.success`)."""

    name: str

    @property
    def objects(self) -> tuple[str, ...]: ...

    @property
    def target_bodies(self) -> tuple[str, ...]: ...

    def placed(self, world: WorldPoints, table_top_z_m: float) -> dict[str, bool]: ...

    def judge(self, world: WorldPoints, table_top_z_m: float) -> dict[str, bool]: ...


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
