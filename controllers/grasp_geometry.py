"""Geometry of a top-down parallel-jaw grasp, in small pure functions (world frame, metres, radians).

The hand's orientation for a grip (:func:`R_world_grip_topdown`, leaned about the closing axis by
:func:`R_world_grip_tilted`), where a handle is grasped (:func:`grasp_point_world_m`), which hand turns a
peg of a given symmetry admits (:func:`place_turns_rad`) and the wrist roll's branches inside its limits
(:func:`branches_rad`, :func:`limit_margin_rad`). :class:`controllers.primitives.MotionPrimitives` plans its
waypoints with them; they know nothing of the simulator.
"""

from __future__ import annotations

import math

import numpy as np

from controllers.errors import InvalidTarget

TWO_PI = 2.0 * math.pi


def wrap_pi(angle_rad: float) -> float:
    """Angle wrapped to [-pi, pi)."""
    return (angle_rad + math.pi) % TWO_PI - math.pi


def R_world_grip_topdown(yaw_rad: float) -> np.ndarray:
    """Grip frame pointing straight down (z = -world z) with its x axis (the fingers' closing
    direction) at azimuth ``yaw_rad`` in the world xy plane. (3, 3)."""
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    return np.array([[c, s, 0.0], [s, -c, 0.0], [0.0, 0.0, -1.0]])


def R_world_grip_tilted(yaw_rad: float, tilt_rad: float) -> np.ndarray:
    """:func:`R_world_grip_topdown` turned by ``tilt_rad`` about its own x axis (the closing direction): the
    approach leans in the vertical plane across the fingers, whose pads stay parallel to a bar they close on.
    With the x axis at ``yaw_rad``, a positive tilt puts the hand above +y (the fingertips towards -y). (3, 3).
    ``tilt_rad`` 0 gives exactly :func:`R_world_grip_topdown`."""
    R = R_world_grip_topdown(yaw_rad)
    if tilt_rad == 0.0:
        return R
    c, s = math.cos(tilt_rad), math.sin(tilt_rad)
    return R @ np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def fingertip_depth_tilted_m(fingertip_depth_m: float, fingertip_half_width_m: float, tilt_rad: float) -> float:
    """How far the lowest fingertip corner reaches below the grip site when the hand is tilted by
    ``tilt_rad`` about its closing axis (the fingertip a box ``2 * fingertip_half_width_m`` wide across it)."""
    return fingertip_depth_m * math.cos(tilt_rad) + fingertip_half_width_m * abs(math.sin(tilt_rad))


def grip_yaw_rad(R_world_grip: np.ndarray) -> float:
    """Azimuth of the grip frame's x axis in the world xy plane, rad."""
    return math.atan2(R_world_grip[1, 0], R_world_grip[0, 0])


def azimuth_rad(vec_xy: np.ndarray) -> float:
    """Azimuth of a world vector's xy part, rad."""
    return math.atan2(vec_xy[1], vec_xy[0])


def grasp_point_world_m(handle_world_m: np.ndarray, center_world_m: np.ndarray,
                        grasp_offset_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Grasp point ``grasp_offset_m`` beyond the handle keypoint along centre -> handle.

    Returns:
        (grasp point (3,) world m, at the handle keypoint's height; unit horizontal
        centre -> handle direction (3,)).
    """
    d = np.asarray(handle_world_m, float) - np.asarray(center_world_m, float)
    d[2] = 0.0
    u = d / np.linalg.norm(d)
    p = np.asarray(handle_world_m, float) + grasp_offset_m * u
    return p, u


def place_turns_rad(target_yaw_rad: float, period_rad: float | None) -> list[float]:
    """The hand turns to try when placing on a peg at ``target_yaw_rad`` that looks the same turned by
    ``period_rad``: the peg's yaw taken into [-period / 2, period / 2), then the other turns by whole periods,
    nearest first (one turn without a period)."""
    if period_rad is None:
        return [target_yaw_rad]
    if not (math.isfinite(period_rad) and period_rad > 0):
        raise InvalidTarget(f"yaw period {period_rad!r} must be a positive number")
    base = (target_yaw_rad + period_rad / 2.0) % period_rad - period_rad / 2.0
    n = max(1, int(round(TWO_PI / period_rad)))
    ks = sorted(range(-(n // 2), n - n // 2), key=lambda k: (abs(k), -k))
    return [base + k * period_rad for k in ks]


def limit_margin_rad(q: float, lo: float, hi: float) -> float:
    """Distance of ``q`` inside [lo, hi] (negative outside)."""
    return min(q - lo, hi - q)


def branches_rad(q_guess: float, lo: float, hi: float, margin: float = 0.0) -> list[float]:
    """The values q_guess + 2 pi k inside [lo + margin, hi - margin]."""
    out = []
    for k in range(-2, 3):
        q = q_guess + k * TWO_PI
        if lo + margin <= q <= hi - margin:
            out.append(q)
    return out
