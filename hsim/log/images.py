"""Camera frames for the log: validated, compressed (PNG or JPEG), and drawn on (a decision's overlay)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import cv2
import numpy as np

from hsim.errors import InvalidConfig

IMAGE_FORMATS = ("png", "jpeg")


@dataclass(frozen=True)
class ImageEncoding:
    """How a log compresses camera frames.

    Attributes:
        image_format: ``"png"`` (lossless, the default: the log is also a dataset) or ``"jpeg"``.
        jpeg_quality: 1..100, for ``"jpeg"``.
    """

    image_format: str = "png"
    jpeg_quality: int = 90

    def __post_init__(self) -> None:
        if self.image_format not in IMAGE_FORMATS:
            raise InvalidConfig(f"image_format must be one of {IMAGE_FORMATS}, got {self.image_format!r}")
        if not (isinstance(self.jpeg_quality, int) and 1 <= self.jpeg_quality <= 100):
            raise InvalidConfig(f"jpeg_quality must be an int in 1..100, got {self.jpeg_quality!r}")


def encode_rgb(rgb: np.ndarray, image_format: str, jpeg_quality: int = 90) -> bytes:
    """(H, W, 3) uint8 RGB -> PNG or JPEG bytes."""
    check_rgb(rgb)
    bgr = cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)
    if image_format == "png":
        ok, buf = cv2.imencode(".png", bgr, [cv2.IMWRITE_PNG_COMPRESSION, 1])
    else:
        ok, buf = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, int(jpeg_quality)])
    if not ok:
        raise ValueError(f"OpenCV could not encode a {rgb.shape} image as {image_format}")
    return buf.tobytes()


def check_rgb(rgb: np.ndarray) -> None:
    """ValueError unless ``rgb`` is an (H, W, 3) uint8 array."""
    if not (isinstance(rgb, np.ndarray) and rgb.dtype == np.uint8 and rgb.ndim == 3 and rgb.shape[2] == 3):
        raise ValueError(
            f"an RGB image must be an (H, W, 3) uint8 array, got "
            f"{getattr(rgb, 'shape', None)} {getattr(rgb, 'dtype', type(rgb).__name__)}"
        )


def draw_overlay(
    rgb: np.ndarray,
    pixels_uv: np.ndarray | Sequence[Sequence[float]],
    labels: Sequence[str] | None = None,
    heatmap: np.ndarray | None = None,
    heatmap_alpha: float = 0.45,
) -> np.ndarray:
    """The decision frame with its keypoints (and optionally a heatmap) drawn on it.

    Args:
        rgb: (H, W, 3) uint8 RGB frame; not modified.
        pixels_uv: (N, 2) keypoint pixels, u right / v down (OpenCV); may be empty.
        labels: N names written next to the keypoints (``None``: their indices).
        heatmap: optional (H, W) float array (e.g. the chosen channel's softmax), any
            scale; normalised to [0, 1], colour-mapped and blended under the keypoints.
        heatmap_alpha: blend weight of the heatmap in [0, 1].
    Returns:
        (H, W, 3) uint8 RGB image.
    """
    check_rgb(rgb)
    h, w = rgb.shape[:2]
    out = rgb.copy()
    if heatmap is not None:
        hm = np.asarray(heatmap, dtype=np.float32)
        if hm.shape != (h, w):
            raise ValueError(f"heatmap must be (H, W) = {(h, w)}, got {hm.shape}")
        lo, hi = float(np.nanmin(hm)), float(np.nanmax(hm))
        norm = np.zeros_like(hm) if hi <= lo else (hm - lo) / (hi - lo)
        colour = cv2.applyColorMap((np.nan_to_num(norm) * 255).astype(np.uint8), cv2.COLORMAP_JET)
        colour = cv2.cvtColor(colour, cv2.COLOR_BGR2RGB)
        out = cv2.addWeighted(out, 1.0 - heatmap_alpha, colour, heatmap_alpha, 0.0)
    pts = np.asarray(pixels_uv, dtype=np.float64).reshape(-1, 2)
    names = list(labels) if labels is not None else [str(i) for i in range(len(pts))]
    if len(names) != len(pts):
        raise ValueError(f"{len(pts)} keypoints but {len(names)} labels")
    scale = max(h, w) / 256.0
    radius = max(4, int(round(6 * scale)))
    thickness = max(1, int(round(scale)))
    font, font_scale = cv2.FONT_HERSHEY_SIMPLEX, max(0.3, 0.4 * scale)
    palette = [(255, 60, 60), (60, 255, 60), (60, 140, 255), (255, 220, 0), (255, 0, 255), (0, 255, 255)]
    for i, ((u, v), name) in enumerate(zip(pts, names)):
        if not (math.isfinite(u) and math.isfinite(v)):
            continue
        c = palette[i % len(palette)]
        centre = (int(round(u)), int(round(v)))
        cv2.circle(out, centre, radius + thickness, (0, 0, 0), 1, lineType=cv2.LINE_AA)
        cv2.circle(out, centre, radius, c, thickness, lineType=cv2.LINE_AA)
        if 0 <= centre[0] < w and 0 <= centre[1] < h:
            out[centre[1], centre[0]] = c  # the keypoint pixel itself
        (tw, th), _ = cv2.getTextSize(name, font, font_scale, 1)
        x = centre[0] + radius + 2 if centre[0] + radius + 2 + tw < w else centre[0] - radius - 2 - tw
        y = centre[1] - radius if centre[1] - radius - th >= 0 else centre[1] + radius + th
        org = (max(0, x), y)
        cv2.putText(out, name, org, font, font_scale, (0, 0, 0), 2, cv2.LINE_AA)
        cv2.putText(out, name, org, font, font_scale, c, 1, cv2.LINE_AA)
    return out


__all__ = ["IMAGE_FORMATS", "ImageEncoding", "check_rgb", "draw_overlay", "encode_rgb"]
