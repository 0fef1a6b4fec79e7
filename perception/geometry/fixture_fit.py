"""A fixture's top face fitted to the depth image: which peg is where, and how it is turned.

In a heightmap a square peg's 32 mm top and a round peg's 40 mm one are a few
cells each, and a network's peg channels can swap them; the yaw from a corner
keypoint 23 mm off the centre moves 11 degrees per pixel. The calibrated depth
image says both more plainly: the pixels whose depth lies on the top face's
plane draw its outline, and the task's scene gives each fixture's top shape (a
square of known side, a disc of known radius). So for a candidate centre, fit
each shape by its centre and yaw to those pixels (soft intersection over union,
coarse then fine), weigh the fit by how well the face's measured area matches
the shape's (a 32 mm square has 1024 mm2, a 40 mm disc 1257: the outline alone,
a few pixels across, tells them apart less well), and give each fixture the
candidate its shape fits best.

Pure functions on arrays and a :class:`~perception.geometry.camera.CameraModel`; the
policy (:mod:`perception.policies.sea_net_policy`) says which keypoints are fixture tops
and where its channels put them.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np

from perception.geometry.camera import CameraModel, back_project, ray_plane_point

#: How far from the top face's plane a depth point still counts as on it, metres.
ON_TOP_TOLERANCE_M = 0.003
#: The fitted outline's soft edge, as a fraction of a pixel (1 / this): sharp enough that a square and a
#: disc of the same size differ in IoU by >= 0.07 on 20 D2 frames, soft enough for a graded optimum.
SOFTNESS_PER_PIXEL = 8.0
#: How far the fit may move a candidate centre, metres.
CENTRE_SEARCH_M = 0.006


@dataclass(frozen=True)
class TopShape:
    """A fixture's top face seen from above.

    Attributes:
        kind: "box" (a square, ``size_m`` its half side) or "disc" (``size_m`` its radius).
        size_m: half side or radius, metres.
        z_m: world height of the face, metres.
    """

    kind: Literal["box", "disc"]
    size_m: float
    z_m: float

    def __post_init__(self) -> None:
        if self.kind not in ("box", "disc"):
            raise ValueError(f"a top shape is a box or a disc, got {self.kind!r}")
        if not (math.isfinite(self.size_m) and self.size_m > 0 and math.isfinite(self.z_m)):
            raise ValueError(f"a top shape needs a positive size and a finite height, got {self.size_m}, {self.z_m}")

    @property
    def circumradius_m(self) -> float:
        return self.size_m * (math.sqrt(2.0) if self.kind == "box" else 1.0)

    @property
    def area_m2(self) -> float:
        return 4.0 * self.size_m ** 2 if self.kind == "box" else math.pi * self.size_m ** 2

    @property
    def yaw_period_rad(self) -> float:
        """The turn after which the face looks the same (a disc: any; 0 stands for that)."""
        return math.pi / 2.0 if self.kind == "box" else 0.0


@dataclass(frozen=True)
class FixtureTop:
    """A fixture's keypoints on its top face: the face's centre keypoint, its shape, and others on it.

    Attributes:
        center: index (task keypoint order) of the keypoint at the face's centre.
        shape: the face.
        on_face: (index, (2,) offset from the centre in the fixture's frame, metres) of the fixture's other
            keypoints on the face (a square peg's corner).
    """

    center: int
    shape: TopShape
    on_face: tuple[tuple[int, tuple[float, float]], ...] = ()


@dataclass(frozen=True)
class TopFit:
    """Where a shape fits best near a candidate: its centre (world x, y), yaw and score in [0, 1].

    ``score`` is the fit's soft IoU times the agreement of the measured face area with the shape's
    (1 - relative difference, at least 0).
    """

    center_xy_m: np.ndarray
    yaw_rad: float
    score: float


def top_face_pixels(depth_m: np.ndarray, camera: CameraModel, center_world_m: np.ndarray, radius_m: float,
                    z_m: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The pixels around a candidate: their rays' points on the plane ``z_m`` and whether their depth lies on it.

    Returns:
        (N, 2) world x, y of each pixel's ray at ``z_m``, (N,) float 1 where the depth point is on the
        plane (within :data:`ON_TOP_TOLERANCE_M`) else 0, and (N,) each pixel's area on the plane, m2.
    """
    h, w = depth_m.shape
    c = np.array([center_world_m[0], center_world_m[1], z_m], dtype=np.float64)
    uv0 = camera.project(c[None])[0][0]
    cell = camera.pixel_size_m(float(np.linalg.norm(c - camera.T_world_cam[:3, 3])))
    r_px = int(math.ceil(radius_m / cell)) + 1
    if not np.all(np.isfinite(uv0)):
        return np.zeros((0, 2)), np.zeros(0), np.zeros(0)
    u0, v0 = int(round(uv0[0])), int(round(uv0[1]))
    us = np.arange(max(u0 - r_px, 0), min(u0 + r_px + 1, w))
    vs = np.arange(max(v0 - r_px, 0), min(v0 + r_px + 1, h))
    if len(us) == 0 or len(vs) == 0:
        return np.zeros((0, 2)), np.zeros(0), np.zeros(0)
    uu, vv = np.meshgrid(us, vs)
    uv = np.stack([uu.ravel(), vv.ravel()], axis=1).astype(np.float64)
    on_plane = ray_plane_point(uv, z_m, camera.K, camera.T_world_cam)[:, :2]
    du = ray_plane_point(uv + [1.0, 0.0], z_m, camera.K, camera.T_world_cam)[:, :2] - on_plane
    dv = ray_plane_point(uv + [0.0, 1.0], z_m, camera.K, camera.T_world_cam)[:, :2] - on_plane
    area = np.abs(du[:, 0] * dv[:, 1] - du[:, 1] * dv[:, 0])
    d = depth_m[uv[:, 1].astype(int), uv[:, 0].astype(int)]
    pts = back_project(uv, d, camera.K, camera.T_world_cam)
    on_top = (np.isfinite(pts[:, 2]) & (np.abs(pts[:, 2] - z_m) <= ON_TOP_TOLERANCE_M)).astype(np.float64)
    near = np.linalg.norm(on_plane - c[:2], axis=1) <= radius_m
    return on_plane[near], on_top[near], area[near]


def _soft_iou(points_xy: np.ndarray, on_top: np.ndarray, shape: TopShape, centers: np.ndarray, yaws: np.ndarray,
              softness_m: float) -> np.ndarray:
    """(C, Y) soft IoU of the shape at each centre (C, 2) and yaw (Y,) with the on-top pixels."""
    d = points_xy[None, :, :] - centers[:, None, :]  # (C, N, 2)
    if shape.kind == "disc":
        signed = np.linalg.norm(d, axis=-1)[:, None, :] - shape.size_m  # (C, 1, N)
    else:
        cos, sin = np.cos(yaws)[None, :, None], np.sin(yaws)[None, :, None]
        qx = cos * d[:, None, :, 0] + sin * d[:, None, :, 1]
        qy = -sin * d[:, None, :, 0] + cos * d[:, None, :, 1]
        signed = np.maximum(np.abs(qx), np.abs(qy)) - shape.size_m  # (C, Y, N)
    inside = 1.0 / (1.0 + np.exp(np.clip(signed / softness_m, -50.0, 50.0)))
    inter = np.minimum(inside, on_top).sum(-1)
    union = np.maximum(inside, on_top).sum(-1)
    score = np.where(union > 0, inter / np.maximum(union, 1e-12), 0.0)
    return np.broadcast_to(score, (len(centers), len(yaws)))


def fit_top(depth_m: np.ndarray, camera: CameraModel, center_world_m: np.ndarray, shape: TopShape) -> TopFit:
    """The shape's best centre and yaw near a candidate centre (coarse grid, then a finer one around it).

    A candidate with no pixel on the face's plane scores 0 (and keeps its centre).
    """
    pts, on_top, area = top_face_pixels(depth_m, camera, center_world_m,
                                        shape.circumradius_m + 2 * CENTRE_SEARCH_M, shape.z_m)
    c0 = np.asarray(center_world_m, dtype=np.float64)[:2]
    if on_top.sum() == 0:
        return TopFit(c0, 0.0, 0.0)
    soft = math.sqrt(float(np.median(area))) / SOFTNESS_PER_PIXEL
    period = shape.yaw_period_rad
    best_c, best_yaw, best = c0, 0.0, -1.0
    for step_m, span_m, yaw_step in ((0.002, CENTRE_SEARCH_M, math.radians(6.0)), (0.0005, 0.0015, math.radians(1.0))):
        offs = np.arange(-span_m, span_m + 1e-9, step_m)
        centers = best_c + np.stack(np.meshgrid(offs, offs), -1).reshape(-1, 2)
        if period == 0.0:
            yaws = np.zeros(1)
        elif best < 0:
            yaws = np.arange(0.0, period, yaw_step)
        else:
            yaws = best_yaw + np.arange(-3.0, 3.0 + 1e-9, 1.0) * yaw_step
        score = _soft_iou(pts, on_top, shape, centers, yaws, soft)
        i, j = np.unravel_index(int(np.argmax(score)), score.shape)
        best_c, best_yaw, best = centers[i], float(yaws[j]), float(score[i, j])
    if period:
        best_yaw = (best_yaw + period / 2.0) % period - period / 2.0
    near = np.linalg.norm(pts - best_c, axis=1) <= shape.circumradius_m + CENTRE_SEARCH_M
    measured = float((on_top * area)[near].sum())
    agreement = max(0.0, 1.0 - abs(measured - shape.area_m2) / shape.area_m2)
    return TopFit(np.asarray(best_c), best_yaw, best * agreement)


def assign_tops(fits: Sequence[Sequence[TopFit]]) -> tuple[int, ...]:
    """Which candidate each fixture gets: distinct candidates with the largest sum of scores.

    Args:
        fits: fits[f][c] is fixture f's shape fitted at candidate c (every fixture over the same candidates,
            at least as many candidates as fixtures).
    """
    n_f, n_c = len(fits), len(fits[0])
    best, best_score = tuple(range(n_f)), -np.inf
    for choice in itertools.permutations(range(n_c), n_f):
        s = sum(fits[f][c].score for f, c in enumerate(choice))
        if s > best_score:
            best, best_score = choice, s
    return best


def merge_candidates(points_xy_m: np.ndarray, within_m: float) -> np.ndarray:
    """Candidate centres (N, 2) with those closer than ``within_m`` to an earlier one dropped (order kept)."""
    kept: list[np.ndarray] = []
    for p in np.asarray(points_xy_m, dtype=np.float64).reshape(-1, 2):
        if np.all(np.isfinite(p)) and all(np.linalg.norm(p - q) >= within_m for q in kept):
            kept.append(p)
    return np.asarray(kept).reshape(-1, 2)
