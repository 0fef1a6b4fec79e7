"""Randomisation specs read from files: a scene's named variants file, a task file's ``"randomization"`` entry.

A variants file (``scenes/<scene>.variants.json``) names specs for robustness runs,
``{"variants": {"dim_moved_light": {...spec...}, ...}}`` with an optional
``"description"``; each spec has the format of `docs/randomization.md`.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from hsim.world.randomize.parse import NAME_RE, checked_table, invalid, randomization_from_dict
from hsim.world.randomize.spec import InvalidRandomization, RandomizationSpec


def _read_json(path: Path) -> Any:
    if not path.is_file():
        raise InvalidRandomization(f"randomisation file {path} does not exist")
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise InvalidRandomization(f"{path}: not valid JSON (line {exc.lineno}: {exc.msg})") from None


def load_variants(path: str | Path) -> dict[str, RandomizationSpec]:
    """Named specs from ``{"variants": {"name": {...spec...}, ...}}`` (optionally a "description")."""
    path = Path(path)
    d = checked_table(_read_json(path), str(path), ("variants", "description"), required=("variants",))
    variants = d["variants"]
    if not isinstance(variants, Mapping) or not variants:
        raise invalid(f"{path}: variants", f"expected an object of named specs, got {variants!r}")
    out: dict[str, RandomizationSpec] = {}
    for name, spec in variants.items():
        if not isinstance(name, str) or not NAME_RE.match(name):
            raise invalid(f"{path}: variants", f"variant name {name!r} must be letters, digits and '_'")
        out[name] = randomization_from_dict(spec, f"{path}: variants.{name}")
    return out


def variant(variants: Mapping[str, RandomizationSpec], name: str) -> RandomizationSpec:
    """Look a variant up by name; the error lists the known ones."""
    if name not in variants:
        raise InvalidRandomization(f"no randomisation variant {name!r} (known: {', '.join(sorted(variants))})")
    return variants[name]


def load_task_randomization(task_path: str | Path) -> RandomizationSpec | None:
    """The ``"randomization"`` entry of a task file, or None when it has none."""
    path = Path(task_path)
    raw = _read_json(path)
    if not isinstance(raw, Mapping) or raw.get("randomization") is None:
        return None
    return randomization_from_dict(raw["randomization"], f"{path}: randomization")
