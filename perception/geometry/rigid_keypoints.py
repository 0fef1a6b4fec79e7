"""Keypoints keep known distances in the world: a read-out that uses them.

A keypoint channel's image-wide softmax can put its peak on the wrong thing
(an unrelated box beside a nut looks enough like the nut's handle, a round peg's
top like a square one's), while the right answer is still a smaller peak of the
same map. A calibrated view turns pixels into world points, and the task knows
two kinds of distance:

- two keypoints of one rigid body are the body's distance apart
  (:class:`RigidPair`);
- keypoints on two fixtures (the pegs) are at least the task's least fixture
  distance apart, less their offsets from the fixtures' origins (:class:`ApartPair`).

So among the few strongest peaks of each channel, take for the keypoints that
such distances link the candidates that keep the most of them, and of those the
strongest (:func:`best_joint_read`). When the strongest peaks already keep them,
they are what is taken, so a frame the plain read-out gets right is read the same.

Pure functions on arrays: the policy (:mod:`perception.policies.sea_net_policy`) does
the pixel-to-world mapping and says which keypoints are linked.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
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


@dataclass(frozen=True)
class ApartPair:
    """Two keypoints (indices in the task's keypoint order) on two fixtures, never closer than ``min_distance_m``."""

    a: int
    b: int
    min_distance_m: float

    def __post_init__(self) -> None:
        if self.a == self.b:
            raise ValueError(f"an apart pair needs two keypoints, got {self.a} twice")
        if not (np.isfinite(self.min_distance_m) and self.min_distance_m > 0):
            raise ValueError(f"an apart pair's distance must be positive, got {self.min_distance_m!r}")


#: A distance rule between two of a joint read-out's keypoints: (k, l, least metres, most metres).
DistanceRule = tuple[int, int, float, float]


def distance_rules(rigid: Sequence[RigidPair], apart: Sequence[ApartPair], tolerance_m: float
                   ) -> list[DistanceRule]:
    """The pairs' distances as (a, b, least, most): a rigid pair within ``tolerance_m``, an apart pair at least."""
    return ([(p.a, p.b, p.distance_m - tolerance_m, p.distance_m + tolerance_m) for p in rigid]
            + [(p.a, p.b, p.min_distance_m, np.inf) for p in apart])


def linked_groups(rules: Sequence[DistanceRule]) -> list[list[int]]:
    """The keypoints the rules link, in connected groups (each sorted; groups in order of their first)."""
    parent: dict[int, int] = {}

    def root(k: int) -> int:
        while parent.setdefault(k, k) != k:
            k = parent[k]
        return k

    for a, b, _, _ in rules:
        parent[root(a)] = root(b)
    groups: dict[int, list[int]] = {}
    for k in sorted(parent):
        groups.setdefault(root(k), []).append(k)
    return sorted(groups.values())


def best_joint_read(points_m: Sequence[np.ndarray], masses: Sequence[np.ndarray],
                    rules: Sequence[DistanceRule]) -> tuple[int, ...] | None:
    """One candidate per keypoint: the choice that keeps the most ``rules``, then has the largest product of
    masses; None when no choice keeps any rule (or the points are NaN).

    Args:
        points_m: per keypoint of the group, (n_k, 3) candidate world points, metres.
        masses: per keypoint, (n_k,) their read-out masses.
        rules: (k, l, least_m, most_m) with k, l indices into ``points_m``: keypoints k and l lie between
            least and most apart.
    """
    pts = [np.asarray(p, dtype=np.float64).reshape(-1, 3) for p in points_m]
    ms = [np.asarray(m, dtype=np.float64).reshape(-1) for m in masses]
    dist = {(k, l): np.linalg.norm(pts[k][:, None, :] - pts[l][None, :, :], axis=-1) for k, l, _, _ in rules}
    best, best_key = None, (0, -np.inf)
    for choice in itertools.product(*(range(len(p)) for p in pts)):
        kept = 0
        for k, l, lo, hi in rules:
            d = dist[(k, l)][choice[k], choice[l]]
            kept += int(np.isfinite(d) and lo <= d <= hi)
        key = (kept, float(np.prod([ms[k][i] for k, i in enumerate(choice)])))
        if kept > 0 and key > best_key:
            best, best_key = choice, key
    return None if best is None else tuple(int(i) for i in best)


def peak_candidates(prob_hw: np.ndarray, count: int, radius_px: int, suppress_px: int
                    ) -> tuple[np.ndarray, np.ndarray]:
    """The ``count`` strongest separate peaks of one probability map.

    Args:
        prob_hw: (H, W) probabilities (one channel's softmax).
        count: how many peaks at most.
        radius_px: each peak is read out as the probability-weighted mean over its
            (2r+1)^2 window (the soft-argmax of :func:`perception.networks.sea_net.argmax_uv`).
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
