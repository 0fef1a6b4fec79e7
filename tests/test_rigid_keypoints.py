"""Rigid keypoint pairs: peaks of a map, the pair that fits the body, the distances the scene measures."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from hsim.scene import load
from hsim.truth import keypoints_world
from perception.rigid_keypoints import RigidPair, best_rigid_pair, peak_candidates

from .conftest import NUT_SCENE


def _blobs(hw: tuple[int, int], centres_uv: list[tuple[float, float]], weights: list[float]) -> np.ndarray:
    v, u = np.mgrid[0:hw[0], 0:hw[1]]
    img = sum(w * np.exp(-((u - cu) ** 2 + (v - cv) ** 2) / (2 * 1.0 ** 2)) for (cu, cv), w in zip(centres_uv, weights))
    return img / img.sum()


def test_peaks_come_strongest_first_at_their_subpixel_centres() -> None:
    prob = _blobs((40, 50), [(10.3, 12.0), (35.0, 30.6), (20.0, 5.0)], [1.0, 3.0, 2.0])
    uv, mass = peak_candidates(prob, 3, radius_px=2, suppress_px=5)
    np.testing.assert_allclose(uv, [[35.0, 30.6], [20.0, 5.0], [10.3, 12.0]], atol=0.15)
    assert mass[0] > mass[1] > mass[2] > 0
    # a peak on the border reads out inside the image, and asking for more peaks than exist is fine
    edge = _blobs((20, 20), [(0.0, 19.0)], [1.0])
    uv, mass = peak_candidates(edge, 10, radius_px=2, suppress_px=5)
    assert np.all((uv >= 0) & (uv <= 19)) and len(uv) >= 1
    with pytest.raises(ValueError):
        peak_candidates(edge, 0, 2, 5)


def test_the_pair_that_fits_the_body_beats_a_stronger_peak_elsewhere() -> None:
    centre = np.array([[0.0, 0.0, 0.83]])
    handle = np.array([[0.20, 0.10, 0.85],    # strongest: a box 22 cm away
                       [0.054, 0.0, 0.84],    # the handle, 5.4 cm from the centre
                       [0.0, 0.30, 0.84]])
    assert best_rigid_pair(handle, np.array([0.5, 0.2, 0.1]), centre, np.array([0.9]), 0.054, 0.015) == (1, 0)
    # when the strongest peaks agree, they are the pair
    handle[0] = [0.05, 0.02, 0.84]
    assert best_rigid_pair(handle, np.array([0.5, 0.2, 0.1]), centre, np.array([0.9]), 0.054, 0.015) == (0, 0)
    # nothing at the body's distance (or only NaN): no pair
    assert best_rigid_pair(handle, np.ones(3), centre, np.ones(1), 0.5, 0.01) is None
    assert best_rigid_pair(np.full((2, 3), np.nan), np.ones(2), centre, np.ones(1), 0.054, 0.015) is None
    with pytest.raises(ValueError):
        RigidPair(1, 1, 0.05)
    with pytest.raises(ValueError):
        RigidPair(0, 1, float("nan"))


def test_the_scene_measures_each_nut_pair_and_the_distance_holds_in_every_reset() -> None:
    scene = load(NUT_SCENE)
    task = scene.task
    pairs = {(task.keypoint_names[p.a], task.keypoint_names[p.b]): p.distance_m for p in task.rigid_pairs}
    assert set(pairs) == {("SquareNut_handle", "SquareNut_center"), ("RoundNut_handle", "RoundNut_center")}
    data = mujoco.MjData(scene.model)
    for seed in (0, 7, 10001):
        scene.reset(data, seed)
        kp = keypoints_world(scene.model, data, task)
        for p in task.rigid_pairs:
            assert np.linalg.norm(kp[p.a] - kp[p.b]) == pytest.approx(p.distance_m, abs=1e-6)
