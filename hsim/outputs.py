"""Output paths checked before any work: a file or a folder hsim is about to write.

Each check makes the folders it needs and proves it can create a file there
(a probe file, removed at once), so an output under a file, under ``/proc``,
in a read-only folder or with the wrong suffix fails in one line
(:class:`~hsim.errors.OutputError`) before an episode, a training run or a
render has been spent on it.
"""

from __future__ import annotations

import errno
import os
import tempfile
import json
from collections.abc import Sequence
from typing import Any
from pathlib import Path

from hsim.errors import DiskFull, OutputError

#: A run folder's summary of its episodes (:func:`hsim.loop.runner.run_episodes` writes it).
SUMMARY_FILE = "summary.json"

#: errno values that mean "no space left": the disk is full, or the user's quota is.
DISK_FULL_ERRNOS = frozenset({errno.ENOSPC, errno.EDQUOT})


def _nearest_file_above(path: Path) -> Path | None:
    for p in path.parents:
        if p.exists():
            return None if p.is_dir() else p
    return None


def _probe(folder: Path, what: Path) -> None:
    """Create and remove a file in ``folder``; OutputError if that is impossible."""
    try:
        fd, name = tempfile.mkstemp(prefix=".hsim-probe-", dir=folder)
    except OSError as exc:
        raise OutputError(f"cannot write {what}: {folder} is not writable ({exc.strerror or exc})") from None
    os.close(fd)
    os.unlink(name)


def check_output_folder(path: str | Path, what: str = "output folder") -> Path:
    """Make the folder ``path`` (and its parents) and prove a file can be created in it.

    Raises:
        OutputError: ``path`` is a file, lies under a file, or cannot be made or written.
    """
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise OutputError(f"{what} {path} is a file, not a folder; pick another path")
    above = _nearest_file_above(path)
    if above is not None:
        raise OutputError(f"cannot write {what} {path}: {above} is a file, not a folder")
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"cannot make {what} {path}: {exc.strerror or exc}") from None
    _probe(path, path)
    return path


def check_output_file(path: str | Path, suffixes: Sequence[str] = (), what: str = "output") -> Path:
    """Make the folder of the file ``path`` and prove the file can be created there.

    Args:
        suffixes: the allowed suffixes (lower case, with the dot), e.g. ``(".png",)``; empty: any.
    Raises:
        OutputError: a wrong suffix, ``path`` is a folder, or its folder cannot be made or written.
    """
    path = Path(path)
    if suffixes and path.suffix.lower() not in suffixes:
        raise OutputError(f"{what} {path} must end in {' or '.join(suffixes)}, got {path.suffix or 'no suffix'!r}")
    if path.is_dir():
        raise OutputError(f"cannot write {what} {path}: it is a folder")
    above = path.parent if path.parent.exists() and not path.parent.is_dir() else _nearest_file_above(path.parent)
    if above is not None:
        raise OutputError(f"cannot write {what} {path}: {above} is a file, not a folder")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"cannot write {what} {path}: cannot make its folder ({exc.strerror or exc})") from None
    _probe(path.parent, path)
    return path


def is_disk_full(exc: BaseException | None) -> bool:
    """Whether ``exc`` (or an exception it was raised from) is an OSError of a full disk or quota."""
    seen = 0
    while exc is not None and seen < 8:
        if isinstance(exc, DiskFull) or (isinstance(exc, OSError) and exc.errno in DISK_FULL_ERRNOS):
            return True
        exc, seen = exc.__cause__ or exc.__context__, seen + 1
    return False


def write_error(path: str | Path, exc: OSError, what: str = "") -> OutputError:
    """The one-line error of a write of ``what`` to ``path`` that failed with ``exc``:
    :class:`~hsim.errors.DiskFull` when the disk or quota is full, else :class:`~hsim.errors.OutputError`."""
    name = f"{what} {path}" if what else str(path)
    if is_disk_full(exc):
        return DiskFull(f"disk full: cannot write {name} ({exc.strerror or exc})")
    return OutputError(f"cannot write {name}: {exc.strerror or exc}")


def read_summary(folder: Path) -> dict[str, Any] | None:
    """The JSON object of ``folder``'s summary.json (None: there is none).

    Raises:
        ValueError: the file is unreadable, not UTF-8, not JSON, or not an object; the message says which.
    """
    p = folder / SUMMARY_FILE
    if not p.is_file():
        return None
    try:
        data = json.loads(p.read_bytes())
    except (OSError, ValueError, RecursionError) as exc:  # ValueError: bad JSON, or bytes that are not UTF-8
        reason = "not UTF-8 text" if isinstance(exc, UnicodeDecodeError) else " ".join(str(exc).split())[:120]
        raise ValueError(reason or type(exc).__name__) from None
    if not isinstance(data, dict):
        raise ValueError("not a JSON object")
    return data


__all__ = ["DISK_FULL_ERRNOS", "SUMMARY_FILE", "check_output_file", "check_output_folder", "is_disk_full", "read_summary",
           "write_error"]
