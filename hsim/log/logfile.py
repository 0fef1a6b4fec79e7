"""The file an episode's MCAP is written through: its first write error kept, a full disk injectable in tests.

foxglove-sdk's MCAP writer does not raise when a message's write fails: it logs
the error (a warning on the Python logger ``foxglove.log_sink_set``) and, its writer now failed,
logs one more for every later message. On a full disk that was hundreds of
``McapError`` lines per episode and nothing the loop could act on.
:class:`~hsim.log.writer.EpisodeLogger` therefore hands foxglove-sdk this
file object instead of a path: the first ``OSError`` a write raises is kept
in :attr:`LogFile.error` (and re-raised to the writer), the logger turns it
into one :class:`~hsim.errors.DiskFull` (or :class:`~hsim.errors.OutputError`)
at once and writes nothing more; :func:`quiet_failed_writes` drops
foxglove-sdk's own lines about the failure meanwhile, so the user reads one.
foxglove-sdk buffers the writes itself, so the file is unbuffered: what it
flushes reaches the operating system.

Test hook, never set in use: ``HSIM_TEST_ENOSPC_AFTER_BYTES=N`` (read when
a file is opened; inherited by the writer process and by worker processes)
makes the log files of each process fail with ``OSError(ENOSPC)`` once N
bytes in all have been written through them, the first failing write
storing what still fits, as a disk that fills up does.
"""

from __future__ import annotations

import errno
import logging
import os
from pathlib import Path

ENOSPC_AFTER_ENV = "HSIM_TEST_ENOSPC_AFTER_BYTES"

#: foxglove-sdk's loggers that report a failed MCAP write (pyo3-log maps Rust's ``::`` to ``.``).
FOXGLOVE_WRITE_LOGGERS = ("foxglove.log_sink_set", "foxglove.mcap_writer", "foxglove.mcap_writer.mcap_sink", "foxglove")

_written_total = 0  # bytes this process wrote through LogFiles (the hook's disk)
_failed_open = 0  # LogFiles of this process that failed and are still open


def _limit() -> int | None:
    text = os.environ.get(ENOSPC_AFTER_ENV, "").strip()
    try:
        return int(text) if text else None
    except ValueError:
        return None


class LogFile:
    """A binary file for foxglove-sdk's MCAP writer (``write``, ``seek``, ``tell``, ``flush``).

    Args:
        path: the file.
        overwrite: replace an existing file (else FileExistsError).

    Attributes:
        error: the first OSError a write, seek or flush raised, or None.
    """

    def __init__(self, path: str | Path, overwrite: bool = True) -> None:
        self.path = Path(path)
        self.error: OSError | None = None
        self._limit = _limit()
        self._f = open(self.path, "wb" if overwrite else "xb", buffering=0)  # noqa: SIM115 - closed in close()

    def _fail(self, exc: OSError) -> None:
        global _failed_open
        if self.error is None:
            self.error = exc
            _failed_open += 1

    def write(self, data: bytes | bytearray | memoryview) -> int:
        global _written_total
        try:
            if self._limit is not None and _written_total + len(data) > self._limit:
                room = max(0, self._limit - _written_total)
                if room:
                    self._f.write(bytes(memoryview(data)[:room]))
                    _written_total += room
                raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(self.path))
            n = self._f.write(data)
            _written_total += n or 0
            return n
        except OSError as exc:
            self._fail(exc)
            raise

    def seek(self, offset: int, whence: int = os.SEEK_SET) -> int:
        try:
            return self._f.seek(offset, whence)
        except OSError as exc:
            self._fail(exc)
            raise

    def tell(self) -> int:
        return self._f.tell()

    def flush(self) -> None:
        try:
            self._f.flush()
        except OSError as exc:
            self._fail(exc)
            raise

    @property
    def closed(self) -> bool:
        return self._f.closed

    def close(self) -> None:
        """Close the file (errors of a failed file ignored: it already reported one)."""
        global _failed_open
        if self._f.closed:
            return
        try:
            self._f.close()
        except OSError as exc:
            self._fail(exc)
        if self.error is not None:
            _failed_open -= 1


#: foxglove-sdk's word for a write refused because an earlier one failed: always after a failure hsim reported.
_AFTER_FAILURE = "AttemptedWriteAfterFailure"


class _DropWhileFailed(logging.Filter):
    """Drops foxglove-sdk's records while a LogFile of this process has failed (hsim reports it itself), and
    its refusals of writes after a failure whenever they come (one can come after that file was closed: a
    race a CI run with two workers met)."""

    def filter(self, record: logging.LogRecord) -> bool:
        return _failed_open <= 0 and _AFTER_FAILURE not in record.getMessage()


_FILTER = _DropWhileFailed()


def quiet_failed_writes() -> None:
    """Install the filter that drops foxglove-sdk's write-error lines while a log file has failed (idempotent)."""
    for name in FOXGLOVE_WRITE_LOGGERS:
        logger = logging.getLogger(name)
        if _FILTER not in logger.filters:
            logger.addFilter(_FILTER)


__all__ = ["ENOSPC_AFTER_ENV", "LogFile", "quiet_failed_writes"]
