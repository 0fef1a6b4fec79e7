"""OKS and accuracies against hand-computed values; the box plot is written."""

from __future__ import annotations

import math

import cv2
import numpy as np

from perception.data.metrics import (classification_accuracy, keypoint_similarity, oks, oks_accuracy, pick_metrics,
                                save_box_plot, threshold_distance_px)


def test_keypoint_similarity_hand_values():
    gt = np.array([[10.0, 10.0]])
    assert keypoint_similarity(gt, gt, 2.0)[0] == 1.0
    # d = 2 (along u), sigma = 2: exp(-4 / 8) = exp(-0.5)
    assert abs(keypoint_similarity(np.array([[12.0, 10.0]]), gt, 2.0)[0] - math.exp(-0.5)) < 1e-12
    # d = 5 (3-4-5), sigma = 20: exp(-25 / 800)
    assert abs(keypoint_similarity(np.array([[13.0, 14.0]]), gt, 20.0)[0] - math.exp(-25 / 800)) < 1e-12


def test_accuracy_threshold_is_sigma_sqrt_2ln2():
    assert abs(threshold_distance_px(2.0) - 2.0 * math.sqrt(2 * math.log(2))) < 1e-12
    gt = np.zeros((4, 2))
    pred = np.array([[2.3, 0.0], [2.4, 0.0], [0.0, 23.0], [0.0, 24.0]])
    # 2.3 < 2.355 < 2.4 at sigma 2; 23 < 23.55 < 24 at sigma 20
    assert oks_accuracy(pred[:2], gt[:2], 2.0) == 0.5
    assert oks_accuracy(pred[2:], gt[2:], 20.0) == 0.5
    assert oks_accuracy(pred, gt, 20.0) == 0.75  # 24 px > 23.55 px


def test_oks_visibility_mean_and_classification():
    gt = np.zeros((1, 2, 2))
    pred = np.array([[[2.0, 0.0], [100.0, 0.0]]])
    assert abs(oks(pred, gt, 2.0)[0] - (math.exp(-0.5) + math.exp(-100 ** 2 / 8)) / 2) < 1e-12
    assert abs(oks(pred, gt, 2.0, np.array([[True, False]]))[0] - math.exp(-0.5)) < 1e-12
    assert classification_accuracy(np.array([0, 1, 1, 0]), np.array([0, 1, 0, 0])) == 0.75


def test_pick_metrics_per_head(tmp_path):
    kps = np.array([[[0.0, 0.0], [50.0, 50.0]], [[10.0, 10.0], [60.0, 60.0]]])
    labels = np.array([0, 1])
    ch = kps + np.array([[[1.0, 0.0], [30.0, 0.0]], [[1.0, 0.0], [0.0, 1.0]]])
    m = pick_metrics(ch[[0, 1], labels], kps[[0, 1], labels], np.array([0, 1]), labels, ch, kps)
    assert m.overall_strict == 1.0 and m.classification == 1.0
    assert m.per_head_strict == (1.0, 0.5) and m.per_head_lenient == (1.0, 0.5)
    assert np.allclose(m.distances_px, [1.0, 1.0])
    png = save_box_plot(tmp_path / "b.png", {"stage 1": np.array([1.0, 2, 3, 40]), "stage 2": np.array([0.5, 1])},
                        "test")
    img = cv2.imread(str(png))
    assert img is not None and img.shape[2] == 3 and (img < 250).any()
