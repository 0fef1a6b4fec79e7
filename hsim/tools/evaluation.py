"""Success rates as they are reported: counts, the 95% Wilson interval, paired comparisons."""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from typing import Any


def wilson_interval(successes: int, n: int, z: float = 1.959964) -> tuple[float, float]:
    """The Wilson score interval of a binomial proportion (default 95%); (0, 1) when n is 0."""
    if n <= 0:
        return 0.0, 1.0
    if not 0 <= successes <= n:
        raise ValueError(f"successes must be in [0, {n}], got {successes}")
    p = successes / n
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    return max(0.0, centre - half), min(1.0, centre + half)


def rate(successes: int, n: int) -> dict[str, Any]:
    """``{successes, episodes, rate, ci95}`` (rate and interval as fractions)."""
    lo, hi = wilson_interval(successes, n)
    return {"successes": successes, "episodes": n, "rate": successes / n if n else None, "ci95": [lo, hi]}


def summary_rate(summary: Mapping[str, Any]) -> dict[str, Any]:
    """:func:`rate` of a run's summary.json."""
    return rate(int(summary["successes"]), int(summary["episodes"]))


def format_rate(r: Mapping[str, Any]) -> str:
    """``"97/100 (97.0%, 95% CI 91.5-99.0)"``."""
    if not r["episodes"]:
        return "-"
    lo, hi = r["ci95"]
    return f"{r['successes']}/{r['episodes']} ({100 * r['rate']:.1f}%, CI {100 * lo:.1f}-{100 * hi:.1f})"


def paired(a: Iterable[Mapping[str, Any]], b: Iterable[Mapping[str, Any]]) -> dict[str, int]:
    """Two runs' episodes on the same seeds: how many seeds only the first, only the second, both solve."""
    sa = {e["seed"]: bool(e["success"]) for e in a}
    sb = {e["seed"]: bool(e["success"]) for e in b}
    common = sorted(set(sa) & set(sb))
    return {"seeds": len(common), "both": sum(sa[s] and sb[s] for s in common),
            "only_first": sum(sa[s] and not sb[s] for s in common),
            "only_second": sum(sb[s] and not sa[s] for s in common)}
