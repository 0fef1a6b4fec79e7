"""Keypoints of one rigid body keep their distance: a read-out that uses it.

A keypoint channel's image-wide softmax can put its peak on the wrong thing
(an unrelated box beside a nut looks enough like the nut's handle), while the
right answer is still a smaller peak of the same map. Two keypoints of one
rigid body are a known distance apart in the world, and a calibrated view
turns pixels into world points: so among the few strongest peaks of both
channels, take the strongest pair whose world distance matches the body's.
When the two strongest peaks already agree, that is the pair taken, so a
frame the plain read-out gets right is read the same.

Pure functions on arrays: the policy (:mod:`perception.sea_net_policy`) does
the pixel-to-world mapping and says which keypoints are a pair.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class RigidPair:
    """Two keypoints (indices in the task's keypoint order) on one rigid body, ``distance_m`` apart."""

    a: int
    b: int
    distance_m: float

    def __post_init__(self) -> None:
        if self.a == self.b:
            raise ValueError(f"a rigid pair needs two keypoints, got {self.a} twice")
        if not (np.isfinite(self.distance_m) and self.distance_m > 0):
            raise ValueError(f"a rigid pair's distance must be positive, got {self.distance_m!r}")


def peak_candidates(prob_hw: np.ndarray, count: int, radius_px: int, suppress_px: int
                    ) -> tuple[np.ndarray, np.ndarray]:
    """The ``count`` strongest separate peaks of one probability map.

    Args:
        prob_hw: (H, W) probabilities (one channel's softmax).
        count: how many peaks at most.
        radius_px: each peak is read out as the probability-weighted mean over its
            (2r+1)^2 window (the soft-argmax of :func:`perception.sea_net.argmax_uv`).
        suppress_px: after a peak is taken, its (2s+1)^2 neighbourhood is not searched again.

    Returns:
        uv (n, 2) pixels and mass (n,) the probability inside each peak's window, strongest first.
    """
    if count < 1 or radius_px < 0 or suppress_px < 0:
        raise ValueError(f"count >= 1, radius_px >= 0, suppress_px >= 0 needed, got {count}, {radius_px}, {suppress_px}")
    prob = np.asarray(prob_hw, dtype=np.float64)
    h, w = prob.shape
    search = prob.copy()
    uvs, masses = [], []
    for _ in range(count):
        flat = int(np.argmax(search))
        v0, u0 = divmod(flat, w)
        if not np.isfinite(search[v0, u0]) or search[v0, u0] < 0:
            break
        vs = slice(max(v0 - radius_px, 0), min(v0 + radius_px + 1, h))
        us = slice(max(u0 - radius_px, 0), min(u0 + radius_px + 1, w))
        win = prob[vs, us]
        mass = float(win.sum())
        vv, uu = np.mgrid[vs, us]
        if mass > 0:
            uvs.append(((win * uu).sum() / mass, (win * vv).sum() / mass))
        else:
            uvs.append((float(u0), float(v0)))
        masses.append(mass)
        search[max(v0 - suppress_px, 0):v0 + suppress_px + 1, max(u0 - suppress_px, 0):u0 + suppress_px + 1] = -1.0
    return np.asarray(uvs, dtype=np.float64).reshape(-1, 2), np.asarray(masses, dtype=np.float64)


def best_rigid_pair(points_a_m: np.ndarray, mass_a: np.ndarray, points_b_m: np.ndarray, mass_b: np.ndarray,
                    distance_m: float, tolerance_m: float) -> tuple[int, int] | None:
    """The candidates (i, j) with the largest ``mass_a[i] * mass_b[j]`` whose world points lie
    ``distance_m`` apart within ``tolerance_m``; None when no pair does (or a point is NaN).

    Args:
        points_a_m, points_b_m: (n, 3) and (m, 3) candidate world points, metres.
        mass_a, mass_b: (n,) and (m,) their read-out masses.
    """
    a = np.asarray(points_a_m, dtype=np.float64).reshape(-1, 3)
    b = np.asarray(points_b_m, dtype=np.float64).reshape(-1, 3)
    d = np.linalg.norm(a[:, None, :] - b[None, :, :], axis=-1)
    ok = np.isfinite(d) & (np.abs(d - distance_m) <= tolerance_m)
    if not ok.any():
        return None
    score = np.where(ok, np.asarray(mass_a, np.float64)[:, None] * np.asarray(mass_b, np.float64)[None, :], -np.inf)
    i, j = np.unravel_index(int(np.argmax(score)), score.shape)
    return int(i), int(j)
