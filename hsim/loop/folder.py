"""A run folder belongs to one run at a time: its lock, the refusal of another run's episodes, resume.

:func:`claim_run_folder` is held for a run's whole life. It checks the
folder can be written (:func:`hsim.outputs.check_output_folder`), takes an
exclusive ``flock`` on ``OUT/.hsim.lock`` (the OS drops it when the process
dies, however it dies) and then looks at what the folder already holds:

- nothing of a run: the run starts;
- another run's ``episode_*.mcap`` / ``summary.json``: refused
  (:class:`RunFolderOccupied`) unless ``overwrite`` (those files are removed
  first; ``hsim run`` without ``--out`` writes ``runs/latest`` and overwrites
  it, as it always did) or ``resume``;
- ``resume``: the recorded run's configuration (``summary.json``'s
  ``config``) must be this one (:class:`ResumeMismatch` names the first
  difference); its finished episodes, those listed in summary.json whose
  MCAP file (when logging) is there, are kept and only the other seeds run.

A second run into a locked folder fails at once with the holder's pid
(:class:`RunFolderLocked`). The lock file stays in the folder: removing it
would let two runs each lock a different file of the same name.
"""

from __future__ import annotations

import fcntl
import os
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from hsim.errors import OutputError, ResumeMismatch, RunFolderLocked, RunFolderOccupied
from hsim.loop.config import RunConfig
from hsim.outputs import SUMMARY_FILE, check_output_folder, read_summary

LOCK_FILE = ".hsim.lock"
EPISODE_GLOB = "episode_*.mcap"

# What a resumed run must share with the recorded one: every setting that can change an episode's outcome.
RESUME_KEYS = ("scene", "perception", "checkpoint", "calibration", "seed", "episodes", "gate_by_grasp",
               "rigid_pairs", "follow_task_order", "randomize", "variant", "variants", "max_grasp_failures",
               "max_looks", "min_confidence", "demo_frame_rate_hz", "log", "faults")


def _path_text(p: Path | None) -> str | None:
    return None if p is None else str(Path(p).resolve())


def recorded_config(config: RunConfig) -> dict[str, Any]:
    """The settings summary.json records for a later ``--resume`` to compare (paths made absolute)."""
    out: dict[str, Any] = {}
    for key in RESUME_KEYS:
        value = getattr(config, key)
        out[key] = _path_text(value) if isinstance(value, Path) else list(value) if isinstance(value, tuple) else value
    return out


@dataclass
class RunFolder:
    """A claimed run folder: where it is and the finished episodes a resumed run keeps.

    Attributes:
        path: the folder.
        kept: summary.json entries of the episodes a resumed run does not run again (by seed order).
    """

    path: Path
    kept: list[dict[str, Any]] = field(default_factory=list)

    @property
    def done_seeds(self) -> set[int]:
        return {int(e["seed"]) for e in self.kept}


def _lock(path: Path) -> int:
    lock = path / LOCK_FILE
    try:
        fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o644)
    except OSError as exc:
        raise OutputError(f"cannot lock {path}: {exc.strerror or exc}") from None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        try:
            holder = os.pread(fd, 32, 0).decode(errors="replace").strip() or "unknown"
        finally:
            os.close(fd)
        raise RunFolderLocked(f"another run (pid {holder}) is writing to {path}; wait for it to finish or pick "
                              f"another --out") from None
    os.ftruncate(fd, 0)
    os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
    return fd


def _previous_files(path: Path) -> list[Path]:
    files = sorted(path.glob(EPISODE_GLOB))
    if (path / SUMMARY_FILE).exists():
        files.append(path / SUMMARY_FILE)
    return files


def _read_summary(path: Path) -> dict[str, Any] | None:
    try:
        data = read_summary(path)
    except ValueError as exc:
        raise ResumeMismatch(f"cannot resume {path}: its {SUMMARY_FILE} is unreadable ({exc}); "
                             f"use --overwrite to start again") from None
    if data is not None and not isinstance(data.get("episodes_list", []), list):
        raise ResumeMismatch(f"cannot resume {path}: its {SUMMARY_FILE} is not a run summary; use --overwrite")
    return data


def _recorded(summary: dict[str, Any]) -> dict[str, Any]:
    """The recorded settings; an older summary without ``config`` gives its top-level fields."""
    rec = summary.get("config")
    if isinstance(rec, dict):
        return rec
    seeds = summary.get("seeds") or [None, None]
    rec = {k: summary.get(k) for k in ("perception",)}
    for k in ("scene", "checkpoint", "calibration"):
        rec[k] = _path_text(Path(summary[k])) if summary.get(k) else None
    if isinstance(seeds, list) and len(seeds) == 2 and all(isinstance(s, int) for s in seeds):
        rec["seed"], rec["episodes"] = seeds[0], seeds[1] - seeds[0] + 1
    return rec


def _check_same_run(path: Path, summary: dict[str, Any], config: RunConfig) -> None:
    want = recorded_config(config)
    for key, got in _recorded(summary).items():
        if key in want and got != want[key]:
            raise ResumeMismatch(f"cannot resume {path}: it was run with {key} {got!r}, this run has {want[key]!r} "
                                 f"(repeat the recorded run's flags with --resume, or use --overwrite)")


def _kept_entries(path: Path, summary: dict[str, Any], config: RunConfig) -> list[dict[str, Any]]:
    seeds = range(config.seed, config.seed + config.episodes)
    kept: dict[int, dict[str, Any]] = {}
    for e in summary.get("episodes_list", []):
        if not (isinstance(e, dict) and isinstance(e.get("seed"), int) and e["seed"] in seeds):
            continue
        if config.log and not (path / f"episode_{e['seed']}.mcap").is_file():
            continue
        kept[e["seed"]] = e
    return [kept[s] for s in sorted(kept)]


@contextmanager
def claim_run_folder(config: RunConfig) -> Iterator[RunFolder]:
    """Hold ``config.out_dir`` for one run (see the module's docstring); released on exit."""
    path = check_output_folder(config.out_dir, what="run folder")
    fd = _lock(path)
    try:
        folder = RunFolder(path)
        previous = _previous_files(path)
        if config.resume:
            summary = _read_summary(path)
            if summary is not None:
                _check_same_run(path, summary, config)
                folder.kept = _kept_entries(path, summary, config)
        elif previous:
            if not config.overwrite:
                raise RunFolderOccupied(
                    f"{path} already holds another run's episodes ({len(previous)} files); pass --resume to finish "
                    f"that run, --overwrite to replace it, or pick another --out")
            for f in previous:
                f.unlink(missing_ok=True)
        yield folder
    finally:
        os.close(fd)  # closing the only descriptor drops the flock


__all__ = ["LOCK_FILE", "RESUME_KEYS", "RunFolder", "claim_run_folder", "recorded_config"]
