"""Gripper-state segmentation (Algorithms 1 and 2) on synthetic noisy traces."""

from __future__ import annotations

import numpy as np
import pytest

from perception.data.segmentation import agreement, change_points, filter_gripper_state, segment_labels


def clean_trace(lengths: list[int]) -> tuple[np.ndarray, np.ndarray]:
    """Alternating open/closed runs and the true segment label of every frame."""
    gs = np.concatenate([np.full(n, k % 2) for k, n in enumerate(lengths)])
    labels = np.concatenate([np.full(n, k) for k, n in enumerate(lengths)])
    return gs, labels


def test_change_points_both_directions() -> None:
    gs = np.array([0, 0, 1, 1, 1, 0, 0, 1])
    np.testing.assert_array_equal(change_points(gs), [2, 5, 7])
    assert change_points(np.array([1])).size == 0


@pytest.mark.parametrize("seed", range(25))
def test_filter_removes_short_actuations_and_keeps_real_ones(seed: int) -> None:
    rng = np.random.default_rng(seed)
    lengths = list(rng.integers(40, 120, size=5))
    gs, truth = clean_trace(lengths)
    noisy = gs.copy()
    window = 8
    # flips shorter than the window (spurious actuations, brief re-grasps), apart from each other
    starts = np.sort(rng.choice(np.arange(1, gs.size - 10, 2 * window), size=int(rng.integers(1, 6)), replace=False))
    for start in starts:
        noisy[start : start + int(rng.integers(1, window - 2))] ^= 1
    filtered = filter_gripper_state(noisy, window)
    runs = np.diff(np.concatenate([[0], change_points(filtered), [filtered.size]]))
    assert np.all(runs[:-1] >= window)  # no short run left (but the last)
    labels = segment_labels(noisy, window, num_classes=5)
    assert agreement(labels, truth) >= 0.97
    np.testing.assert_array_equal(segment_labels(gs, window, 5), truth)


def test_labels_cap_at_last_class() -> None:
    gs, _ = clean_trace([20, 20, 20, 20, 20, 20])
    assert segment_labels(gs, 5, num_classes=5).max() == 4


def test_window_validation_and_shapes() -> None:
    with pytest.raises(ValueError, match="window"):
        filter_gripper_state(np.zeros(5), 0)
    with pytest.raises(ValueError, match="shapes"):
        agreement(np.zeros(3), np.zeros(4))
