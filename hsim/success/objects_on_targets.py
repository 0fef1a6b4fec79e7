"""robosuite's success rule for putting objects on target bodies (NutAssembly's nuts on pegs).

Each object counts as placed when its body is within ``xy_tolerance_m`` of its
target body in x and y and lower than the table top plus
``max_height_above_table_m``; the task succeeds when every object is placed and
the gripper is clear of it: robosuite's reach term
``1 - tanh(reach_scale_per_m * d) < max_reach_reward`` (about 4.2 cm for
robosuite's constants). The constants live in the task data
(``success`` block of ``scenes/<task>.task.json``); this module is the only
code that reads them.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from hsim.success.base import WorldPoints, clearance_for_reach_m, finite, gripper_clear, reach_constants, require

NAME = "robosuite_objects_on_pegs"


@dataclass(frozen=True)
class ObjectsOnTargets:
    """The rule with its constants (world frame, metres).

    Attributes:
        pairs: (object name, target body name) per object.
        xy_tolerance_m: largest |dx| and |dy| between object and target body.
        max_height_above_table_m: the object's body must be below table top + this.
        reach_scale_per_m / max_reach_reward: robosuite's gripper-clearance term.
    """

    pairs: tuple[tuple[str, str], ...]
    xy_tolerance_m: float
    max_height_above_table_m: float
    reach_scale_per_m: float
    max_reach_reward: float
    name: str = NAME
    needs_contacts: ClassVar[bool] = False

    @classmethod
    def from_dict(cls, raw: Mapping[str, Any], where: str) -> ObjectsOnTargets:
        pairs = tuple((str(p["object"]), str(p["target_body"])) for p in require(raw, "pairs", where))
        return cls(
            pairs=pairs,
            xy_tolerance_m=finite(require(raw, "xy_tolerance_m", where), f"{where}: xy_tolerance_m", positive=True),
            max_height_above_table_m=finite(require(raw, "max_height_above_table_m", where),
                                            f"{where}: max_height_above_table_m"),
            **reach_constants(raw, where),
        )

    # -- what the rule reads ---------------------------------------------------------
    @property
    def objects(self) -> tuple[str, ...]:
        return tuple(o for o, _t in self.pairs)

    @property
    def target_bodies(self) -> tuple[str, ...]:
        """Static bodies the rule reads (logged on /tf so the log alone can be judged)."""
        return tuple(t for _o, t in self.pairs)

    @property
    def min_gripper_clearance_m(self) -> float:
        """The gripper-object distance above which the reach term is below its limit."""
        return clearance_for_reach_m(self.reach_scale_per_m, self.max_reach_reward)

    # -- judging (pure functions of world positions) ---------------------------------------
    def placed(self, world: WorldPoints, table_top_z_m: float) -> dict[str, bool]:
        """Object name -> on its target (ignoring where the gripper is)."""
        out: dict[str, bool] = {}
        for obj, target in self.pairs:
            p = np.asarray(world.objects[obj], dtype=float)
            t = np.asarray(world.bodies[target], dtype=float)
            out[obj] = bool(abs(p[0] - t[0]) < self.xy_tolerance_m and abs(p[1] - t[1]) < self.xy_tolerance_m
                            and p[2] < table_top_z_m + self.max_height_above_table_m)
        return out

    def judge(self, world: WorldPoints, table_top_z_m: float) -> dict[str, bool]:
        """Object name -> placed with the gripper clear of it (robosuite's ``_check_success`` per object)."""
        return {obj: on and gripper_clear(world.grip_world_m, world.objects[obj], self.reach_scale_per_m,
                                       self.max_reach_reward)
                for obj, on in self.placed(world, table_top_z_m).items()}
