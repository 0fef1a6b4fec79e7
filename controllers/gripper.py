"""Gripper commands and grasp detection.

A grasp is judged from proprioception (the finger opening: fully closed means
the fingers missed, still open means they did not close on anything) and, when
the caller names the object's body, from contacts between finger geoms and
that body. The body id is only used to *detect* contact; targets never come
from the simulator.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from controllers.errors import InvalidConfig
from controllers.robot import BoundRobot


@dataclass(frozen=True)
class GraspCheckConfig:
    """Thresholds of :func:`check_grasp`.

    Attributes:
        min_opening_m: total finger opening below which the gripper closed fully (missed).
        max_opening_m: opening above which the fingers did not close on anything.
        require_contact: when an object body is given, require every finger to touch it.
    """

    min_opening_m: float = 0.006
    max_opening_m: float = 0.07
    require_contact: bool = True

    def __post_init__(self) -> None:
        if not (math.isfinite(self.min_opening_m) and math.isfinite(self.max_opening_m)
                and 0.0 <= self.min_opening_m < self.max_opening_m):
            raise InvalidConfig(
                f"GraspCheckConfig needs 0 <= min_opening_m < max_opening_m, got "
                f"{self.min_opening_m!r}, {self.max_opening_m!r}"
            )


@dataclass(frozen=True)
class GraspState:
    """Result of a grasp check.

    Attributes:
        grasped: the object is judged held.
        opening_m: total finger opening, m.
        finger_contacts: per finger body, whether it touches the object (empty when no body was given).
        reason: why not grasped (None when grasped).
    """

    grasped: bool
    opening_m: float
    finger_contacts: tuple[bool, ...]
    reason: str | None


def finger_opening_m(robot: BoundRobot, data: mujoco.MjData) -> float:
    """Total distance the fingers are apart from fully closed, m (sum of |finger joint|)."""
    return float(np.sum(np.abs(data.qpos[robot.gripper_qpos_adr])))


def opening_fraction(finger_qpos_m: np.ndarray, open_ctrl: np.ndarray) -> float:
    """The fingers' opening as a fraction of fully open: sum |finger joint| / sum |open ctrl|."""
    return float(np.sum(np.abs(finger_qpos_m)) / np.sum(np.abs(open_ctrl)))


def finger_contacts(robot: BoundRobot, data: mujoco.MjData, body_id: int) -> tuple[bool, ...]:
    """Per finger body: whether any of its geoms is in contact with a geom of ``body_id``."""
    model = robot.model
    touching = [False] * len(robot.finger_body_ids)
    finger_of = {int(g): i for i, geoms in enumerate(robot.finger_geom_ids) for g in geoms}
    for c in data.contact[: data.ncon]:
        g1, g2 = int(c.geom1), int(c.geom2)
        for a, b in ((g1, g2), (g2, g1)):
            if a in finger_of and model.geom_bodyid[b] == body_id:
                touching[finger_of[a]] = True
    return tuple(touching)


def check_grasp(robot: BoundRobot, data: mujoco.MjData, body_id: int | None = None,
                config: GraspCheckConfig | None = None) -> GraspState:
    """Judge whether the closed gripper holds something (and, with ``body_id``, that object)."""
    cfg = config or GraspCheckConfig()
    opening = finger_opening_m(robot, data)
    contacts = finger_contacts(robot, data, body_id) if body_id is not None and body_id >= 0 else ()
    reason = None
    if opening < cfg.min_opening_m:
        reason = f"grasp missed: the fingers closed fully (opening {opening * 1e3:.1f} mm)"
    elif opening > cfg.max_opening_m:
        reason = f"grasp missed: the fingers did not close (opening {opening * 1e3:.1f} mm)"
    elif contacts and cfg.require_contact and not all(contacts):
        reason = f"grasp missed: finger contacts with the object {contacts} (opening {opening * 1e3:.1f} mm)"
    return GraspState(grasped=reason is None, opening_m=opening, finger_contacts=contacts, reason=reason)
