"""Success rules, found by name: the one table of them.

``SUCCESS_RULES`` is the one table of success rules: the ``rule`` field of a
task's ``success`` block names an entry, and the entry parses the rest of the
block. A new rule is one new module and one row here.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, Callable

from hsim.errors import InvalidTask
from hsim.success.base import SuccessRule, WorldPoints
from hsim.success.objects_in_bins import ObjectsInBins
from hsim.success.objects_on_targets import ObjectsOnTargets
from hsim.success.stacked import Stacked

SUCCESS_RULES: dict[str, Callable[[Mapping[str, Any], str], SuccessRule]] = {
    ObjectsOnTargets.name: ObjectsOnTargets.from_dict,
    ObjectsInBins.name: ObjectsInBins.from_dict,
    Stacked.name: Stacked.from_dict,
}


def success_rule_from_dict(raw: Mapping[str, Any], where: str) -> SuccessRule:
    """The success rule a task's ``success`` block names, with its constants."""
    name = raw.get("rule") if isinstance(raw, Mapping) else None
    if name not in SUCCESS_RULES:
        raise InvalidTask(f"{where}: unknown success rule {name!r} (known: {sorted(SUCCESS_RULES)})")
    return SUCCESS_RULES[name](raw, f"{where}: success")


__all__ = ["SUCCESS_RULES", "SuccessRule", "WorldPoints", "success_rule_from_dict"]
