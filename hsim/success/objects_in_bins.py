"""robosuite's success rule for putting objects into regions of a bin (PickPlace: each object in its quadrant).

Each object counts as placed when its body lies strictly inside its region: a box given as ranges of x, y and
z relative to a bin body's position (robosuite's PickPlace: the target bin's position, shifted by the
object's quadrant of the bin's size, up to 0.1 m above the bin's origin); the task succeeds when every object is placed and the
gripper is clear of it, by robosuite's reach term ``1 - tanh(reach_scale_per_m * d) < max_reach_reward``. The
regions and constants live in the task data (``success`` block of ``scenes/<task>.task.json``); this module is
the only code that reads them.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from hsim.errors import InvalidTask
from hsim.success.base import WorldPoints, clearance_for_reach_m, finite, gripper_clear, reach_constants, require

NAME = "robosuite_objects_in_bins"


@dataclass(frozen=True)
class BinRegion:
    """Where one object must end up: open ranges relative to ``bin_body``'s position, metres, world axes."""

    object: str
    bin_body: str
    x_range_m: tuple[float, float]
    y_range_m: tuple[float, float]
    z_range_m: tuple[float, float]

    def contains(self, pos_world_m: np.ndarray, bin_world_m: np.ndarray) -> bool:
        d = np.asarray(pos_world_m, dtype=float) - np.asarray(bin_world_m, dtype=float)
        return all(lo < v < hi for v, (lo, hi) in zip(d, (self.x_range_m, self.y_range_m, self.z_range_m)))


@dataclass(frozen=True)
class ObjectsInBins:
    """The rule with its constants.

    Attributes:
        regions: one :class:`BinRegion` per object.
        reach_scale_per_m / max_reach_reward: robosuite's gripper-clearance term.
    """

    regions: tuple[BinRegion, ...]
    reach_scale_per_m: float
    max_reach_reward: float
    name: str = NAME
    needs_contacts: ClassVar[bool] = False

    @classmethod
    def from_dict(cls, raw: Mapping[str, Any], where: str) -> ObjectsInBins:
        regions = []
        for i, b in enumerate(require(raw, "bins", where)):
            w = f"{where}: bins[{i}]"
            ranges = []
            for axis in ("x_range_m", "y_range_m", "z_range_m"):
                r = require(b, axis, w)
                if not (isinstance(r, (list, tuple)) and len(r) == 2):
                    raise InvalidTask(f"{w}: {axis} must be [low, high], got {r!r}")
                lo, hi = finite(r[0], f"{w}: {axis}"), finite(r[1], f"{w}: {axis}")
                if not lo < hi:
                    raise InvalidTask(f"{w}: {axis} must have low < high, got {r!r}")
                ranges.append((lo, hi))
            regions.append(BinRegion(str(require(b, "object", w)), str(require(b, "bin_body", w)), *ranges))
        if not regions:
            raise InvalidTask(f"{where}: bins must name at least one object")
        return cls(
            regions=tuple(regions),
            **reach_constants(raw, where),
        )

    # -- what the rule reads ---------------------------------------------------------
    @property
    def objects(self) -> tuple[str, ...]:
        return tuple(r.object for r in self.regions)

    @property
    def target_bodies(self) -> tuple[str, ...]:
        """Static bodies the rule reads (logged on /tf so the log alone can be judged)."""
        return tuple(dict.fromkeys(r.bin_body for r in self.regions))

    @property
    def min_gripper_clearance_m(self) -> float:
        """The gripper-object distance above which the reach term is below its limit."""
        return clearance_for_reach_m(self.reach_scale_per_m, self.max_reach_reward)

    # -- judging (pure functions of world positions) ---------------------------------------
    def placed(self, world: WorldPoints, table_top_z_m: float) -> dict[str, bool]:
        """Object name -> inside its region (ignoring where the gripper is)."""
        del table_top_z_m  # the regions are relative to their bins
        return {r.object: r.contains(world.objects[r.object], world.bodies[r.bin_body]) for r in self.regions}

    def judge(self, world: WorldPoints, table_top_z_m: float) -> dict[str, bool]:
        """Object name -> placed with the gripper clear of it (robosuite's ``_check_success`` per object)."""
        return {obj: inside and gripper_clear(world.grip_world_m, world.objects[obj], self.reach_scale_per_m,
                                       self.max_reach_reward)
                for obj, inside in self.placed(world, table_top_z_m).items()}
