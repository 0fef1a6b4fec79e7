"""OKS keypoint similarity, accuracies and distance box plots (thesis eqs. 2.16-2.20).

ks = exp(-d^2 / (2 sigma^2)), d the Euclidean pixel distance; a prediction is
correct when ks > gamma (0.5). The thesis's keypoints are all visible and one
per class, so OKS = ks (eq. 2.18). Solving ks > gamma: d < sigma *
sqrt(-2 ln gamma), i.e. d < 2.355 px at sigma 2 and 23.55 px at sigma 20.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

SIGMA_STRICT_PX = 2.0
SIGMA_LENIENT_PX = 20.0
GAMMA = 0.5


def pixel_distance(pred_uv: np.ndarray, gt_uv: np.ndarray) -> np.ndarray:
    """(..., 2), (..., 2) pixels -> (...) Euclidean distance in pixels."""
    d = np.asarray(pred_uv, dtype=np.float64) - np.asarray(gt_uv, dtype=np.float64)
    return np.sqrt((d**2).sum(-1))


def keypoint_similarity(pred_uv: np.ndarray, gt_uv: np.ndarray, sigma_px: float) -> np.ndarray:
    """Eq. 2.16: ks = exp(-||gt - p||^2 / (2 sigma^2)); shape (...)."""
    if sigma_px <= 0:
        raise ValueError(f"sigma_px must be > 0, got {sigma_px}")
    d = pixel_distance(pred_uv, gt_uv)
    return np.exp(-(d**2) / (2.0 * sigma_px**2))


def oks(pred_uv: np.ndarray, gt_uv: np.ndarray, sigma_px: float,
        visible: np.ndarray | None = None) -> np.ndarray:
    """Eq. 2.17 over the keypoint axis: (N, k, 2) -> (N,) mean ks over visible keypoints (NaN if none)."""
    ks = keypoint_similarity(pred_uv, gt_uv, sigma_px)
    vis = np.ones(ks.shape, bool) if visible is None else np.asarray(visible, bool)
    with np.errstate(invalid="ignore", divide="ignore"):
        return (ks * vis).sum(-1) / vis.sum(-1)


def oks_accuracy(pred_uv: np.ndarray, gt_uv: np.ndarray, sigma_px: float, gamma: float = GAMMA) -> float:
    """Eq. 2.19: fraction of predictions with ks > gamma; (N, 2), (N, 2) -> float in [0, 1]."""
    ks = keypoint_similarity(pred_uv, gt_uv, sigma_px)
    if ks.size == 0:
        return float("nan")
    return float((ks > gamma).mean())


def classification_accuracy(pred: np.ndarray, labels: np.ndarray) -> float:
    """Eq. 2.20: fraction of correct class predictions."""
    pred, labels = np.asarray(pred), np.asarray(labels)
    return float((pred == labels).mean()) if labels.size else float("nan")


def threshold_distance_px(sigma_px: float, gamma: float = GAMMA) -> float:
    """The distance below which ks > gamma."""
    return sigma_px * math.sqrt(-2.0 * math.log(gamma))


@dataclass(frozen=True)
class PickMetrics:
    """Accuracies of a pick model on a test set (fractions in [0, 1]).

    Attributes:
        overall_strict / overall_lenient: OKS accuracy of the chosen pick at 2 / 20 px.
        classification: class accuracy (NaN for models without a head).
        per_head_strict / per_head_lenient: accuracy of each channel's argmax
            against its own keypoint (visible ones; NaN where a model has none).
        distances_px: distance of the chosen pick to the labelled target, per image.
    """

    overall_strict: float
    overall_lenient: float
    classification: float
    per_head_strict: tuple[float, ...]
    per_head_lenient: tuple[float, ...]
    distances_px: tuple[float, ...]

    def as_dict(self) -> dict:
        return {
            "overall_strict": self.overall_strict, "overall_lenient": self.overall_lenient,
            "classification": self.classification, "per_head_strict": list(self.per_head_strict),
            "per_head_lenient": list(self.per_head_lenient), "distances_px": list(self.distances_px),
        }


def pick_metrics(pick_uv: np.ndarray, target_uv: np.ndarray, chosen: np.ndarray | None,
                 labels: np.ndarray, channel_uv: np.ndarray | None = None,
                 keypoints_uv: np.ndarray | None = None, visible: np.ndarray | None = None) -> PickMetrics:
    """All the thesis's numbers from predictions in one pixel frame.

    Args:
        pick_uv: (N, 2) chosen pick; target_uv: (N, 2) labelled target.
        chosen: (N,) predicted class, or None (no classification head).
        labels: (N,) true class.
        channel_uv: (N, k, 2) every channel's pixel (NaN allowed); keypoints_uv: (N, k, 2).
        visible: (N, k) bool.
    """
    dist = pixel_distance(pick_uv, target_uv)
    strict = oks_accuracy(pick_uv, target_uv, SIGMA_STRICT_PX)
    lenient = oks_accuracy(pick_uv, target_uv, SIGMA_LENIENT_PX)
    cls = classification_accuracy(chosen, labels) if chosen is not None else float("nan")
    heads_s: list[float] = []
    heads_l: list[float] = []
    if channel_uv is not None and keypoints_uv is not None:
        k = keypoints_uv.shape[1]
        vis = np.ones(keypoints_uv.shape[:2], bool) if visible is None else np.asarray(visible, bool)
        for j in range(k):
            m = vis[:, j] & np.isfinite(channel_uv[:, j]).all(-1)
            if not m.any():
                heads_s.append(float("nan"))
                heads_l.append(float("nan"))
                continue
            heads_s.append(oks_accuracy(channel_uv[m, j], keypoints_uv[m, j], SIGMA_STRICT_PX))
            heads_l.append(oks_accuracy(channel_uv[m, j], keypoints_uv[m, j], SIGMA_LENIENT_PX))
    return PickMetrics(strict, lenient, cls, tuple(heads_s), tuple(heads_l), tuple(float(x) for x in dist))


def _box_stats(values: np.ndarray) -> tuple[float, float, float, float, float]:
    """Whisker low, Q1, median, Q3, whisker high (1.5 IQR rule, clipped to the data)."""
    q1, med, q3 = np.percentile(values, [25, 50, 75])
    iqr = q3 - q1
    lo = float(values[values >= q1 - 1.5 * iqr].min())
    hi = float(values[values <= q3 + 1.5 * iqr].max())
    return lo, float(q1), float(med), float(q3), hi


def save_box_plot(path: Path, groups: dict[str, np.ndarray], title: str,
                  y_label: str = "distance to ground truth [px]") -> Path:
    """Write a box plot PNG (one box per group, e.g. per stage), drawn with OpenCV.

    Outliers beyond 1.5 IQR are drawn as dots; the y axis is linear from 0 to
    the largest value shown. Returns the path.
    """
    import cv2

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    names = list(groups)
    W, H, left, right, top, bottom = max(480, 120 + 110 * len(names)), 420, 70, 20, 40, 50
    img = np.full((H, W, 3), 255, np.uint8)
    vals = [np.asarray(groups[n], float) for n in names]
    vmax = max([float(np.nanmax(v)) for v in vals if v.size] + [1.0])
    base = 10.0 ** math.floor(math.log10(vmax))
    ymax = next(m * base for m in (1.0, 2.0, 2.5, 5.0, 10.0) if m * base >= vmax)
    y_of = lambda y: int(round(H - bottom - (H - top - bottom) * min(y, ymax) / ymax))  # noqa: E731
    font = cv2.FONT_HERSHEY_SIMPLEX
    cv2.putText(img, title, (left, 25), font, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
    for i in range(6):
        yv = ymax * i / 5
        y = y_of(yv)
        cv2.line(img, (left, y), (W - right, y), (225, 225, 225), 1)
        cv2.putText(img, f"{yv:g}", (5, y + 4), font, 0.4, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.line(img, (left, top), (left, H - bottom), (0, 0, 0), 1)
    cv2.putText(img, y_label, (left, H - 10), font, 0.4, (0, 0, 0), 1, cv2.LINE_AA)
    slot = (W - left - right) / max(1, len(names))
    for i, (name, v) in enumerate(zip(names, vals)):
        cx = int(left + slot * (i + 0.5))
        cv2.putText(img, name, (cx - 4 * len(name), H - bottom + 18), font, 0.4, (0, 0, 0), 1, cv2.LINE_AA)
        v = v[np.isfinite(v)]
        if v.size == 0:
            continue
        lo, q1, med, q3, hi = _box_stats(v)
        hw = int(slot * 0.25)
        cv2.line(img, (cx, y_of(lo)), (cx, y_of(q1)), (0, 0, 0), 1)
        cv2.line(img, (cx, y_of(q3)), (cx, y_of(hi)), (0, 0, 0), 1)
        cv2.line(img, (cx - hw // 2, y_of(lo)), (cx + hw // 2, y_of(lo)), (0, 0, 0), 1)
        cv2.line(img, (cx - hw // 2, y_of(hi)), (cx + hw // 2, y_of(hi)), (0, 0, 0), 1)
        cv2.rectangle(img, (cx - hw, y_of(q3)), (cx + hw, y_of(q1)), (200, 140, 60), -1)
        cv2.rectangle(img, (cx - hw, y_of(q3)), (cx + hw, y_of(q1)), (0, 0, 0), 1)
        cv2.line(img, (cx - hw, y_of(med)), (cx + hw, y_of(med)), (0, 0, 255), 2)
        for o in v[(v < lo) | (v > hi)]:
            cv2.circle(img, (cx, y_of(float(o))), 2, (80, 80, 80), -1)
    cv2.imwrite(str(path), img)
    return path
