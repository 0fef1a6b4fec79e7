"""hsim's exceptions: one root, each named after the condition it reports.

Every error a user can cause derives from :class:`HsimError`; the CLI prints
its message as one line and exits non-zero. The message names the bad thing
and, where there is one, the fix.
"""

from __future__ import annotations

import signal


class HsimError(Exception):
    """Root of every error hsim reports to a user."""


class SceneNotFound(HsimError):
    """The scene (or task) file does not exist."""


class MalformedScene(HsimError):
    """MuJoCo could not parse or compile the scene's MJCF."""


class InvalidTask(HsimError):
    """The task data is malformed or names something the scene lacks."""


class CameraNotFound(InvalidTask):
    """The scene has no camera of the name the task's perception uses."""


class InvalidConfig(HsimError):
    """A configuration value is out of its valid range."""


class CalibrationError(HsimError):
    """A calibration file is unreadable or a calibration could not be estimated."""


class CheckpointError(HsimError):
    """A checkpoint is unreadable or was made for another task."""


class McapReadError(HsimError):
    """An MCAP file is unreadable or truncated."""


class StudyError(HsimError):
    """A perception study was asked for an unknown dataset, preset or model, or could not run."""


class TruncatedMcap(McapReadError):
    """An MCAP file was cut short (a hard kill, a full disk, a partial copy).

    Attributes:
        recovered_messages: how many messages could be read up to the cut.
        recovered: what was read (an :class:`hsim.log.reader.EpisodeLog`), or None.
    """

    def __init__(self, message: str, recovered_messages: int = 0, recovered: object | None = None) -> None:
        super().__init__(message)
        self.recovered_messages = recovered_messages
        self.recovered = recovered


class OutputError(HsimError):
    """An output file (a video, exported frames) could not be written or does not read back."""


class RunFolderLocked(OutputError):
    """Another run (a live process) is writing into the run folder asked for."""


class RunFolderOccupied(OutputError):
    """The run folder holds another run's episodes and neither --resume nor --overwrite was given."""


class ResumeMismatch(InvalidConfig):
    """``--resume`` was asked for a folder whose recorded run has another configuration."""


class NotARunFolder(HsimError):
    """A folder asked to be reported on holds no run (no summary.json, no robustness or data-efficiency table)."""


class RenderError(HsimError):
    """MuJoCo could not make the offscreen frame asked for (its size, the GL context)."""


class DiskFull(OutputError):
    """A write failed because the disk (or the user's quota) is full (ENOSPC, EDQUOT)."""


class TrainStateError(HsimError):
    """``hsim train``'s resumable state is missing, unreadable, in the way of a fresh training, or was made
    by another training (other settings, demonstrations or scene)."""


class WorkerFailed(HsimError):
    """A run's worker process ended while starting, before it could run an episode (more often than it has workers)."""


class RayNotInstalled(HsimError):
    """``--ray`` was asked for and Ray (the optional ``ray`` extra) is not installed."""


class RayClusterError(HsimError):
    """The Ray instance could not be started or the cluster asked for could not be joined, or it has no room for
    one worker."""


class SignalInterrupt(KeyboardInterrupt):
    """A signal stopped the process: SIGINT (Ctrl-C), SIGTERM, or the death of the process that started it.

    Not an :class:`HsimError`: a stop, not an error. It is a ``KeyboardInterrupt``, so it unwinds every
    ``with`` block as Ctrl-C does and each open episode log is closed as interrupted, with :attr:`reason`
    in its outcome (see :func:`hsim.failures.interrupted_outcome`). Raised by :mod:`hsim.signals`.

    Attributes:
        signum: the signal's number.
        reason: what stopped the process, as recorded: the signal's name (``"SIGTERM"``) or a phrase.
    """

    def __init__(self, signum: int, reason: str | None = None) -> None:
        self.signum = int(signum)
        self.reason = reason or signal.Signals(self.signum).name
        super().__init__(self.reason)

    def __reduce__(self) -> tuple[type, tuple[int, str]]:
        return type(self), (self.signum, self.reason)
