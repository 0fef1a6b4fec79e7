"""Why an episode did not succeed, as a value: a kind from one enum and a detail string.

Counting, diagnosis and tests read :attr:`Failure.kind`; the detail is for
people. ``summary.json`` writes both per episode (``failure`` = the detail,
``failure_kind`` = the kind's snake_case identifier) and ``failures_by_kind``
counts the identifiers.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum


class FailureKind(str, Enum):
    """Every way an episode can fail; the value is the identifier written to summary.json."""

    TIMEOUT = "timeout"
    """The task's simulated time limit passed."""
    UNSURE_PERCEPTION = "unsure_perception"
    """The policy stayed below its confidence, or its pixels had no valid depth, for too many looks."""
    CLASS_WRONG = "class_wrong"
    """Perception chose a sub-task the state did not call for (diagnosed against ground truth)."""
    KEYPOINT_OFF = "keypoint_off"
    """A keypoint the failed action used was more than a few pixels off (diagnosed)."""
    GRASP_FAILED = "grasp_failed"
    """The gripper missed its object more often than the retries allow."""
    WRONG_OBJECT = "wrong_object"
    """The look after a pick saw the meant object away from the hand (another one, or none, held) more often
    than the retries allow, or the held one could not be put back (:mod:`hsim.loop.held`)."""
    PICK_FAILED = "pick_failed"
    """The pick could not be carried out (unreachable or nonsensical target)."""
    PLACE_FAILED = "place_failed"
    """The place could not be carried out."""
    NOT_ON_TARGET = "not_on_target"
    """The policy said done, but the success rule does not hold."""
    PARK_FAILED = "park_failed"
    """The arm could not return to its parking posture."""
    CONTROL_FAILED = "control_failed"
    """Another motion (e.g. opening the gripper at the start) failed."""
    SIMULATION_NAN = "simulation_nan"
    """The simulated state became non-finite."""
    INTERRUPTED = "interrupted"
    """Ctrl-C, SIGTERM or the death of the run's main process stopped the episode before its end (the detail
    names the signal)."""
    WORKER_DIED = "worker_died"
    """The process running the episode died in it (killed, a segfault, out of memory), on its first try and
    again on its one retry in a fresh process; the episode has no outcome of its own. A run of several worker
    processes records it (:mod:`hsim.loop.workers`), and so does any other executor of episodes (Ray, ...)."""
    CRASHED = "crashed"
    """An unexpected error ended the episode (a bug; the detail names the error)."""
    UNREACHABLE_SAMPLE = "unreachable_sample"
    """The reset placed a nut or a peg where the arm has no IK solution for a grasp or a place it needs
    (:mod:`hsim.actions.reach`): the sample is rejected, as MimicGen's wide resets reject it, and the loop does not run.
    Counted in ``summary.json`` (``rejected``); the rate over accepted samples leaves it out."""


@dataclass(frozen=True)
class Failure:
    """One failed episode's reason.

    Attributes:
        kind: what kind of failure it is.
        detail: a one-line explanation for people (never parsed).
    """

    kind: FailureKind
    detail: str

    def __post_init__(self) -> None:
        object.__setattr__(self, "kind", FailureKind(self.kind))

    def caused(self, kind: FailureKind, why: str) -> Failure:
        """This failure re-labelled by a diagnosis: ``kind``, with ``why`` in front of the detail."""
        return Failure(kind, f"{why}: {self.detail}")


@dataclass(frozen=True)
class Outcome:
    """How an episode ended.

    Attributes:
        success: the task's success rule held at the end.
        failure: None on success, else why not.
        interrupted: the episode was stopped before its end (Ctrl-C, SIGTERM, an error).
        stats: the episode's figures (summary.json's ``stats``), or None.
    """

    success: bool
    failure: Failure | None = None
    interrupted: bool = False
    stats: dict | None = None


def interrupted_outcome(exc_type: type[BaseException] | None, exc: BaseException | None) -> Outcome | None:
    """The outcome of an episode that an exception ended (None if none did)."""
    if exc_type is None:
        return None
    if issubclass(exc_type, (KeyboardInterrupt, SystemExit)):
        # a signal names itself (SignalInterrupt.reason: "SIGTERM", ...); a bare Ctrl-C is KeyboardInterrupt
        reason = getattr(exc, "reason", None) or exc_type.__name__
        return Outcome(False, Failure(FailureKind.INTERRUPTED, f"interrupted ({reason})"), interrupted=True)
    first = str(exc).strip().splitlines()[0] if exc is not None and str(exc).strip() else ""
    return Outcome(False, Failure(FailureKind.CRASHED, f"{exc_type.__name__}: {first}".rstrip(": ")), interrupted=True)


def count_by_kind(kinds: list[FailureKind | str | None]) -> dict[str, int]:
    """``{identifier: count}`` over the failed episodes (None entries are successes)."""
    counts: dict[str, int] = {}
    for k in kinds:
        if k is not None:
            key = FailureKind(k).value
            counts[key] = counts.get(key, 0) + 1
    return counts
