"""Charts of success rates with their 95% Wilson intervals, drawn with OpenCV (PNG)."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import cv2
import numpy as np

_COLOURS = [(200, 90, 30), (40, 150, 40), (40, 40, 200), (150, 60, 150), (20, 150, 200)]  # BGR
_FONT = cv2.FONT_HERSHEY_SIMPLEX


def _text(img: np.ndarray, s: str, org: tuple[int, int], scale: float = 0.45, colour=(0, 0, 0), thick: int = 1,
          anchor: str = "left") -> None:
    (w, h), _ = cv2.getTextSize(s, _FONT, scale, thick)
    x, y = org
    if anchor == "right":
        x -= w
    elif anchor == "centre":
        x -= w // 2
    cv2.putText(img, s, (int(x), int(y + h / 2)), _FONT, scale, colour, thick, cv2.LINE_AA)


def _write(path: Path, img: np.ndarray) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(path), img):
        raise OSError(f"could not write {path}")
    return path


def rate_bars(path: Path, groups: Sequence[str], series: Mapping[str, Sequence[Mapping[str, Any] | None]],
              title: str) -> Path:
    """Horizontal bars: one row per group, one bar per series (success rate with its 95% interval)."""
    names = list(series)
    row_h = 14 * len(names) + 12
    left, right, top, bottom = 170, 40, 50, 45
    W, H = 820, top + bottom + row_h * len(groups)
    img = np.full((H, W, 3), 255, np.uint8)
    x0, x1 = left, W - right

    def px(v: float) -> int:
        return int(round(x0 + (x1 - x0) * v))

    for t in range(0, 11):
        x = px(t / 10)
        cv2.line(img, (x, top - 5), (x, H - bottom), (225, 225, 225), 1)
        _text(img, f"{10 * t}", (x, H - bottom + 14), 0.4, anchor="centre")
    _text(img, "success rate [%] with 95% Wilson interval", ((x0 + x1) // 2, H - 12), 0.45, anchor="centre")
    _text(img, title, (W // 2, 20), 0.55, anchor="centre", thick=1)
    for gi, g in enumerate(groups):
        y_row = top + gi * row_h
        _text(img, g, (left - 8, y_row + row_h // 2), 0.42, anchor="right")
        for si, name in enumerate(names):
            r = series[name][gi]
            if r is None or not r.get("episodes"):
                continue
            y = y_row + 6 + si * 14
            c = _COLOURS[si % len(_COLOURS)]
            cv2.rectangle(img, (x0, y), (px(r["rate"]), y + 10), c, -1)
            lo, hi = r["ci95"]
            cv2.line(img, (px(lo), y + 5), (px(hi), y + 5), (0, 0, 0), 1)
            for v in (lo, hi):
                cv2.line(img, (px(v), y + 2), (px(v), y + 8), (0, 0, 0), 1)
            _text(img, f"{100 * r['rate']:.0f}", (px(max(hi, r["rate"])) + 4, y + 5), 0.35)
    for si, name in enumerate(names):  # legend
        x = left + si * 160
        cv2.rectangle(img, (x, 32), (x + 12, 42), _COLOURS[si % len(_COLOURS)], -1)
        _text(img, name, (x + 16, 37), 0.42)
    return _write(path, img)


def robustness_plot(path: Path, result: Mapping[str, Any]) -> Path:
    """The robustness table as bars (the tested perception and the oracle per variant)."""
    rows = result["rows"]
    from hsim.policies.registry import REFERENCE_PERCEPTION as ref

    names = [result["perception"]] + ([ref] if any(ref in r for r in rows) else [])
    return rate_bars(path, [r["variant"] for r in rows], {n: [r.get(n) for r in rows] for n in names},
                     f"robustness, {result['episodes']} episodes per bar (seeds {result['seeds'][0]}-)")


def curves(path: Path, xs: Sequence[float], series: Mapping[str, Sequence[Mapping[str, Any] | None]], title: str,
           x_label: str) -> Path:
    """Success rate against x (log scale), one line per series, with 95% Wilson intervals."""
    W, H, left, right, top, bottom = 760, 480, 70, 30, 60, 60
    img = np.full((H, W, 3), 255, np.uint8)
    lx = [math.log(x) for x in xs]
    lo_x, hi_x = min(lx) - 0.15, max(lx) + 0.15

    def P(x: float, y: float) -> tuple[int, int]:
        return (int(round(left + (W - left - right) * (math.log(x) - lo_x) / (hi_x - lo_x))),
                int(round(H - bottom - (H - top - bottom) * y)))

    for t in range(0, 11):
        y = P(xs[0], t / 10)[1]
        cv2.line(img, (left, y), (W - right, y), (225, 225, 225), 1)
        _text(img, f"{10 * t}", (left - 8, y), 0.4, anchor="right")
    for x in xs:
        px_, _ = P(x, 0)
        cv2.line(img, (px_, top), (px_, H - bottom), (235, 235, 235), 1)
        _text(img, f"{x:g}", (px_, H - bottom + 14), 0.42, anchor="centre")
    _text(img, x_label, ((left + W - right) // 2, H - 18), 0.45, anchor="centre")
    _text(img, "success [%]", (12, top - 20), 0.42)
    _text(img, title, (W // 2, 18), 0.55, anchor="centre")
    for si, (name, rates) in enumerate(series.items()):
        c = _COLOURS[si % len(_COLOURS)]
        pts = []
        for x, r in zip(xs, rates):
            if r is None or not r.get("episodes"):
                continue
            p = P(x, r["rate"])
            lo, hi = r["ci95"]
            cv2.line(img, P(x, lo), P(x, hi), c, 1)
            for v in (lo, hi):
                a = P(x, v)
                cv2.line(img, (a[0] - 4, a[1]), (a[0] + 4, a[1]), c, 1)
            cv2.circle(img, p, 4, c, -1, cv2.LINE_AA)
            pts.append(p)
        for a, b in zip(pts, pts[1:]):
            cv2.line(img, a, b, c, 2, cv2.LINE_AA)
        lx_ = left + 10 + si * 170
        cv2.line(img, (lx_, 40), (lx_ + 20, 40), c, 2)
        _text(img, name, (lx_ + 26, 40), 0.42)
    return _write(path, img)
