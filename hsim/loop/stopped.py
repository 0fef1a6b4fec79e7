"""A run that a full disk stopped: its summary.json marked so, and one line that says what was kept.

A failed write during a run (an episode's MCAP file, summary.json) raises
:class:`~hsim.errors.DiskFull` from wherever it met the full disk: the writer
process (:mod:`hsim.log.process`), an in-process logger in a worker
(:mod:`hsim.log.writer`), the runner's own summary. :func:`stopped_by_disk_full`
is what the run does then: summary.json is rewritten with the episodes it
already listed (each of them finished, its MCAP file complete), marked
``interrupted`` with the error, and the error's message grows the count and the
way on (free space, then the same command with ``--resume``). Where even
summary.json cannot be written the line says so, and which files are complete.
"""

from __future__ import annotations

import json
from typing import Any

from hsim.errors import DiskFull, HsimError
from hsim.loop.config import RunConfig
from hsim.loop.folder import SUMMARY_FILE


def _listed_entries(config: RunConfig) -> list[dict[str, Any]]:
    """The episodes summary.json lists now (the runner rewrites it after each finished one)."""
    try:
        data = json.loads((config.out_dir / SUMMARY_FILE).read_bytes())
    except (OSError, ValueError):
        return []
    entries = data.get("episodes_list") if isinstance(data, dict) else None
    return [e for e in entries if isinstance(e, dict) and isinstance(e.get("seed"), int)] if isinstance(entries, list) \
        else []


def stopped_by_disk_full(config: RunConfig, error: HsimError | OSError) -> DiskFull:
    """Record the run as stopped by ``error`` (a full disk) and return the one-line error to raise.

    Writes ``summary.json`` (via a temporary file) with the episodes it listed, ``interrupted`` true and
    ``error`` the message; when that write fails too, the message says so.
    """
    from hsim.loop.runner import summarize

    message = str(error)
    if isinstance(error, OSError):
        from hsim.outputs import write_error

        message = str(write_error(error.filename or config.out_dir / SUMMARY_FILE, error))
    entries = _listed_entries(config)
    summary = summarize(config, entries, interrupted=True)
    summary["error"] = message
    path = config.out_dir / SUMMARY_FILE
    tmp = path.with_suffix(".json.tmp")
    try:
        tmp.write_text(json.dumps(summary, indent=2))
        tmp.replace(path)
    except OSError:
        tmp.unlink(missing_ok=True)
        return DiskFull(f"{message}; the run stopped, and {path} could not be written either: the "
                        f"{len(entries)} episodes finished before are complete MCAP files in {config.out_dir}; free "
                        f"space, then run the same command with --resume")
    return DiskFull(f"{message}; the run stopped: {len(entries)} finished episodes are listed in {path}; free space, "
                    f"then run the same command with --resume")


__all__ = ["stopped_by_disk_full"]
