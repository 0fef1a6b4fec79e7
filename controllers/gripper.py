"""Gripper commands and grasp detection from the robot's own senses.

A grasp is judged from the finger encoders: fully closed means the fingers
missed, still open means they did not close on anything, and a finger that
closed to its end while the other stopped has nothing between them (one finger
pushed the object, or touched a neighbour). What was grasped is not known here:
the loop sees it with the camera after the lift (:mod:`hsim.loop.held`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from controllers.errors import InvalidConfig
from controllers.sensors import RobotIO


@dataclass(frozen=True)
class GraspCheckConfig:
    """Thresholds of :func:`check_grasp`.

    Attributes:
        min_opening_m: total finger opening below which the gripper closed fully (missed).
        max_opening_m: opening above which the fingers did not close on anything.
        min_finger_stop_m: each finger must have stopped at least this far short of its closed end
            (a finger that closed all the way touches nothing).
    """

    min_opening_m: float = 0.006
    max_opening_m: float = 0.07
    min_finger_stop_m: float = 0.003

    def __post_init__(self) -> None:
        if not (math.isfinite(self.min_opening_m) and math.isfinite(self.max_opening_m)
                and 0.0 <= self.min_opening_m < self.max_opening_m):
            raise InvalidConfig(
                f"GraspCheckConfig needs 0 <= min_opening_m < max_opening_m, got "
                f"{self.min_opening_m!r}, {self.max_opening_m!r}"
            )
        if not (math.isfinite(self.min_finger_stop_m) and 0.0 <= self.min_finger_stop_m < self.min_opening_m):
            raise InvalidConfig(f"GraspCheckConfig.min_finger_stop_m must be in [0, min_opening_m), "
                                f"got {self.min_finger_stop_m!r}")


@dataclass(frozen=True)
class GraspState:
    """Result of a grasp check.

    Attributes:
        grasped: something is judged held between the fingers.
        opening_m: total finger opening, m.
        finger_stops_m: per finger, how far short of its closed end it stopped, m.
        wrist_force_N: (3,) the wrist sensor's force at the check, N (zeros without a sensor).
        reason: why not grasped (None when grasped).
    """

    grasped: bool
    opening_m: float
    finger_stops_m: tuple[float, ...]
    wrist_force_N: tuple[float, ...]
    reason: str | None


def opening_fraction(finger_qpos_m: np.ndarray, open_ctrl: np.ndarray) -> float:
    """The fingers' opening as a fraction of fully open: sum |finger joint| / sum |open ctrl|."""
    return float(np.sum(np.abs(finger_qpos_m)) / np.sum(np.abs(open_ctrl)))


def check_grasp(io: RobotIO, config: GraspCheckConfig | None = None) -> GraspState:
    """Judge from the finger encoders whether the closed gripper holds something."""
    cfg = config or GraspCheckConfig()
    opening = io.finger_opening_m()
    stops = tuple(float(v) for v in np.abs(io.finger_q_m()))
    reason = None
    if opening < cfg.min_opening_m:
        reason = f"grasp missed: the fingers closed fully (opening {opening * 1e3:.1f} mm)"
    elif opening > cfg.max_opening_m:
        reason = f"grasp missed: the fingers did not close (opening {opening * 1e3:.1f} mm)"
    elif min(stops) < cfg.min_finger_stop_m:
        reason = (f"grasp missed: a finger closed to its end with nothing against it (fingers "
                  f"{', '.join(f'{v * 1e3:.1f}' for v in stops)} mm from closed)")
    return GraspState(grasped=reason is None, opening_m=opening, finger_stops_m=stops,
                      wrist_force_N=tuple(float(v) for v in io.wrist_force_N()), reason=reason)
