"""Keypoints read together: peaks of a map, the choice that keeps a rigid body's distance and two fixtures'
least distance, the distances the scene measures."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from hsim.scene import load
from hsim.world.truth import keypoints_world
from perception.geometry.rigid_keypoints import (ApartPair, RigidPair, best_joint_read, distance_rules, linked_groups,
                                        peak_candidates)

from .conftest import NUT_SCENE, REPO


def _blobs(hw: tuple[int, int], centres_uv: list[tuple[float, float]], weights: list[float]) -> np.ndarray:
    v, u = np.mgrid[0:hw[0], 0:hw[1]]
    img = sum(w * np.exp(-((u - cu) ** 2 + (v - cv) ** 2) / (2 * 1.0 ** 2)) for (cu, cv), w in zip(centres_uv, weights))
    return img / img.sum()


def test_peaks_come_strongest_first_at_their_subpixel_centres() -> None:
    prob = _blobs((40, 50), [(10.3, 12.0), (35.0, 30.6), (20.0, 5.0)], [1.0, 3.0, 2.0])
    uv, mass = peak_candidates(prob, 3, radius_px=2, suppress_px=5)
    np.testing.assert_allclose(uv, [[35.0, 30.6], [20.0, 5.0], [10.3, 12.0]], atol=0.15)
    assert mass[0] > mass[1] > mass[2] > 0
    # a hand-made map with a known peak: the soft-argmax of its window, exactly, and the window's mass
    known = np.zeros((20, 30))
    known[7, 12], known[7, 13], known[6, 12] = 0.5, 0.25, 0.25   # (u=12, v=7) with mass to its right and above
    known[15, 25] = 0.2                                           # a weaker separate peak
    known /= known.sum()
    uv, mass = peak_candidates(known, 2, radius_px=1, suppress_px=3)
    np.testing.assert_allclose(uv, [[12.25, 6.75], [25.0, 15.0]], atol=1e-9)
    np.testing.assert_allclose(mass, [1.0 / 1.2, 0.2 / 1.2], atol=1e-9)
    uv, mass = peak_candidates(known, 1, radius_px=0, suppress_px=0)  # no window: the argmax pixel itself
    np.testing.assert_allclose(uv, [[12.0, 7.0]])
    np.testing.assert_allclose(mass, [0.5 / 1.2])
    # a peak on the border: the window is cut by the image, so its mean lies inward of the centre (0, 19) by
    # the one-sided Gaussian weights; asking for more peaks than exist gives the blob's tails, all weaker
    edge = _blobs((20, 20), [(0.0, 19.0)], [1.0])
    uv, mass = peak_candidates(edge, 10, radius_px=2, suppress_px=5)
    g = np.exp(-np.arange(3) ** 2 / 2.0)
    inward = float((g * np.arange(3)).sum() / g.sum())
    np.testing.assert_allclose(uv[0], [inward, 19.0 - inward], atol=1e-9)
    assert mass[0] == pytest.approx(edge[17:20, 0:3].sum(), abs=1e-12)
    assert len(uv) == 10 and np.all(mass[1:] < 0.05 * mass[0])
    with pytest.raises(ValueError):
        peak_candidates(edge, 0, 2, 5)


def _pair(a: np.ndarray, ma: np.ndarray, b: np.ndarray, mb: np.ndarray, d: float, tol: float):
    return best_joint_read([a, b], [ma, mb], distance_rules([RigidPair(0, 1, d)], [], tol))


def test_the_pair_that_fits_the_body_beats_a_stronger_peak_elsewhere() -> None:
    centre = np.array([[0.0, 0.0, 0.83]])
    handle = np.array([[0.20, 0.10, 0.85],    # strongest: a box 22 cm away
                       [0.054, 0.0, 0.84],    # the handle, 5.4 cm from the centre
                       [0.0, 0.30, 0.84]])
    assert _pair(handle, np.array([0.5, 0.2, 0.1]), centre, np.array([0.9]), 0.054, 0.015) == (1, 0)
    # when the strongest peaks agree, they are the pair
    handle[0] = [0.05, 0.02, 0.84]
    assert _pair(handle, np.array([0.5, 0.2, 0.1]), centre, np.array([0.9]), 0.054, 0.015) == (0, 0)
    # nothing at the body's distance (or only NaN): no pair
    assert _pair(handle, np.ones(3), centre, np.ones(1), 0.5, 0.01) is None
    assert _pair(np.full((2, 3), np.nan), np.ones(2), centre, np.ones(1), 0.054, 0.015) is None
    with pytest.raises(ValueError):
        RigidPair(1, 1, 0.05)
    with pytest.raises(ValueError):
        RigidPair(0, 1, float("nan"))


def test_two_fixtures_read_together_are_kept_apart() -> None:
    """Both peg channels peak on one peg: the weaker peak of one goes to the other peg."""
    peg_a, peg_b = [0.1, 0.1, 0.95], [-0.1, -0.1, 0.95]
    square = np.array([peg_a, peg_b])                      # its strongest peak on peg a
    round_ = np.array([peg_a, peg_b])                      # also on peg a, more sure of it
    rules = distance_rules([], [ApartPair(0, 1, 0.22)], 0.015)
    assert rules == [(0, 1, 0.22, np.inf)]
    assert best_joint_read([square, round_], [np.array([0.6, 0.3]), np.array([0.9, 0.1])], rules) == (1, 0)
    # a rigid corner beside the square peg's centre joins the same group and follows it
    corner = np.array([[-0.084, -0.084, 0.95], [0.116, 0.116, 0.95]])
    rules = distance_rules([RigidPair(0, 2, 0.0226)], [ApartPair(0, 1, 0.22)], 0.005)
    assert linked_groups(rules) == [[0, 1, 2]]
    choice = best_joint_read([square, round_, corner], [np.array([0.6, 0.3]), np.array([0.9, 0.1]),
                                                        np.array([0.7, 0.2])], rules)
    assert choice == (1, 0, 0)
    with pytest.raises(ValueError):
        ApartPair(0, 1, 0.0)


def test_the_wide_scene_links_its_peg_keypoints() -> None:
    task = load(REPO / "scenes" / "nut_assembly_d2.xml").task
    apart = {(task.keypoint_names[p.a], task.keypoint_names[p.b]): p.min_distance_m for p in task.apart_pairs}
    assert apart == pytest.approx({("peg1_top", "peg2_top"): 0.22,
                                   ("peg1_corner", "peg2_top"): 0.22 - float(np.hypot(0.016, 0.016))})
    assert load(NUT_SCENE).task.apart_pairs == ()  # fixed pegs: nothing to keep apart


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
