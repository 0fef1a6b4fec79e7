"""Synthetic datasets: determinism by seed, labels consistent with what is drawn."""

from __future__ import annotations

import numpy as np

from perception.data.synthetic import MARKER_RGB, dual_target, sequential, simplified_sequential


def test_same_seed_same_bytes_other_seed_differs():
    for make, n in ((dual_target, 6), (sequential, 1), (simplified_sequential, 2)):
        a, b, c = make(n, 3), make(n, 3), make(n, 4)
        assert np.array_equal(a.images_rgb, b.images_rgb) and np.array_equal(a.keypoints_uv, b.keypoints_uv)
        assert np.array_equal(a.labels, b.labels)
        assert not np.array_equal(a.images_rgb, c.images_rgb)


def test_dual_target_layout_and_markers():
    d = dual_target(40, 0)
    assert d.images_rgb.shape == (40, 224, 224, 3) and d.keypoints_uv.shape == (40, 2, 2)
    assert set(np.unique(d.labels)) == {0, 1}
    for img, kp in zip(d.images_rgb, d.keypoints_uv):
        for u, v in kp.astype(int):
            assert tuple(img[v, u]) == MARKER_RGB  # the target dot is drawn at its keypoint
    # a square (blue, (40, 90, 200)) is present exactly when the label is 0
    has_square = np.array([((img == (40, 90, 200)).all(-1)).sum() > 50 for img in d.images_rgb])
    assert np.array_equal(has_square, d.labels == 0)


def test_dual_target_pairs_differ_only_in_cue():
    d = dual_target(10, 1, paired=True)
    assert np.array_equal(d.labels, np.tile([0, 1], 5))
    assert np.array_equal(d.keypoints_uv[0::2], d.keypoints_uv[1::2])
    diff = (d.images_rgb[0] != d.images_rgb[1]).any(-1)
    ys, xs = np.nonzero(diff)
    assert 0 < len(ys) and np.ptp(ys) < 40 and np.ptp(xs) < 40  # only the cue's region changes


def test_sequential_segments_and_end_effector():
    s = sequential(2, 0)
    assert len(s) == 36 and s.keypoints_uv.shape == (36, 4, 2)
    assert s.labels[:18].tolist() == [0] * 5 + [1] * 4 + [2] * 5 + [3] * 4
    assert np.array_equal(s.groups, np.repeat([0, 1], 18))
    red = (s.images_rgb[..., 0] > 200) & (s.images_rgb[..., 1] < 60) & (s.images_rgb[..., 2] < 60)
    assert red.reshape(36, -1).any(-1).all()  # the EE is in every frame
    # after placing, the square sits on the pentagon
    assert np.allclose(s.keypoints_uv[10, 0], s.keypoints_uv[10, 1])


def test_simplified_sequential_alternates_sequences():
    s = simplified_sequential(2, 0)
    assert len(s) == 20 and s.labels[:10].tolist() == [0] * 5 + [1] * 5
    star_yellow = (200, 180, 20)
    assert not (s.images_rgb[:10] == star_yellow).all(-1).any()
    assert (s.images_rgb[10:] == star_yellow).all(-1).any()
