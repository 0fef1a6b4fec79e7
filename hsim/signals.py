"""Signals as stops: each raises :class:`~hsim.errors.SignalInterrupt` once; children start deaf to Ctrl-C and hear
of their parent's death.

A run stops on SIGINT (Ctrl-C) and SIGTERM alike: :func:`stop_on_signals`
makes them raise ``SignalInterrupt`` (a ``KeyboardInterrupt``, so every
``with`` block unwinds and each open episode log is closed as interrupted,
with the signal's name as its reason). The handler fires once and then
ignores every stop signal, so a second Ctrl-C (or the parent's forwarded
signal arriving after the terminal's) cannot break the clean-up of the first.

A Ctrl-C in a terminal reaches the whole process group, children included.
A child still importing would print a KeyboardInterrupt traceback, and one
in an episode would stop on its own before its parent decides anything.
:func:`start_quietly` starts a ``multiprocessing`` child with SIGINT and
SIGTERM blocked from its first instruction (a signal mask survives ``fork``
and ``exec``; the parent holds them meanwhile, so neither is lost there). The
child installs its own handlers when it is ready (:func:`stop_on_signals` or
:func:`ignore_stop_signals`, which also unblock them): a stop that came while
it booted then arrives, or is dropped, without a traceback.

:func:`die_with_parent` has :data:`PARENT_DIED` delivered to a child when
its parent ends, however it ends (SIGKILL included): Linux's
``prctl(PR_SET_PDEATHSIG)``, elsewhere a thread that polls ``os.getppid()``.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import signal
import sys
import threading
import time
from collections.abc import Iterable, Iterator
from typing import Any

from hsim.errors import SignalInterrupt

#: The signals that stop a run.
STOP_SIGNALS: tuple[signal.Signals, ...] = (signal.SIGINT, signal.SIGTERM)
#: The signal a child gets when its parent dies (:func:`die_with_parent`).
PARENT_DIED = signal.SIGUSR1
#: The reason recorded for a stop by a signal that does not speak for itself.
REASONS: dict[int, str] = {PARENT_DIED: "the run's main process died"}

_PR_SET_PDEATHSIG = 1
_WATCH_PERIOD_S = 0.5


def _in_main_thread() -> bool:
    return threading.current_thread() is threading.main_thread()


def _unblock(signums: Iterable[int]) -> None:
    if hasattr(signal, "pthread_sigmask"):
        signal.pthread_sigmask(signal.SIG_UNBLOCK, set(signums))


def _swallow(_signum: int, _frame: Any) -> None:
    """A stop signal after the first: nothing to do, the stop is under way."""


def stop_on_signals(signums: Iterable[int] = STOP_SIGNALS) -> dict[int, Any]:
    """Make each of ``signums`` raise :class:`SignalInterrupt`, once: the first one ignores them all from then on.

    Unblocks them (a child of :func:`start_quietly` starts with them blocked). Returns the previous handlers,
    for :func:`restore_handlers`; call it from the main thread only.
    """
    signums = tuple(signums)
    previous = {s: signal.getsignal(s) for s in signums}

    def handler(signum: int, _frame: Any) -> None:
        for s in signums:  # (not SIG_IGN: a second signal already caught would be reported as a "race")
            signal.signal(s, _swallow)
        raise SignalInterrupt(signum, REASONS.get(signum))

    for s in signums:
        signal.signal(s, handler)
    _unblock(signums)
    return previous


def ignore_stop_signals(signums: Iterable[int] = (*STOP_SIGNALS, PARENT_DIED)) -> None:
    """Ignore ``signums`` from now on (and unblock them): a child whose parent alone decides when it stops."""
    signums = tuple(signums)
    for s in signums:
        signal.signal(s, signal.SIG_IGN)
    _unblock(signums)


def restore_handlers(previous: dict[int, Any]) -> None:
    """Put back the handlers :func:`stop_on_signals` returned."""
    for s, h in previous.items():
        signal.signal(s, signal.SIG_DFL if h is None else h)


@contextlib.contextmanager
def stops_held(signums: Iterable[int] = (*STOP_SIGNALS, PARENT_DIED)) -> Iterator[None]:
    """Hold ``signums`` back for the block: one that arrives meanwhile is delivered right after it.

    For what must not be cut in two: a process start, Ray's start-up, and pipe writes (a stop raised inside
    ``Connection.send`` blocked on a full pipe leaves half a message there, and the reader then reads garbage,
    not the close that follows). Outside the main thread, or where the platform cannot block signals, the
    block runs as it is.
    """
    if not _in_main_thread() or not hasattr(signal, "pthread_sigmask"):
        yield
        return
    signums = tuple(signums)
    arrived: list[int] = []
    # The mask keeps the kernel from interrupting the main thread; the holding handlers catch what another
    # thread (OpenBLAS's, EGL's) receives, which Python would otherwise hand to the main thread's next bytecode.
    previous = {s: signal.signal(s, lambda signum, _frame: arrived.append(signum)) for s in signums}
    old_mask = signal.pthread_sigmask(signal.SIG_BLOCK, set(signums))
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old_mask)  # (a pending one reaches the holding handler)
        restore_handlers(previous)
        for signum in dict.fromkeys(arrived):  # each once, in the order they came, to the handler in place
            signal.raise_signal(signum)


def start_quietly(process: Any) -> None:
    """``process.start()`` (a ``multiprocessing`` process) with SIGINT and SIGTERM held in the parent and blocked in
    the child until it says otherwise.

    The child inherits the mask of the thread that forks it, across ``exec``: a stop sent to it while it boots
    waits, pending, until it installs its handlers. A stop sent to the parent meanwhile is delivered right after
    the start, to the parent's own handler. (The parent ignored SIGINT for the moment of the start once, for the
    child to inherit; a Ctrl-C that another of its threads dequeued then was discarded, and the run went on.)
    """
    if os.name == "posix":
        # The first spawn starts multiprocessing's resource tracker, which blocks these two for its own child and
        # then unblocks them: inside the hold, that would undo the mask before our child is forked.
        from multiprocessing import resource_tracker

        resource_tracker.ensure_running()
    with stops_held(STOP_SIGNALS):
        process.start()


def _prctl_pdeathsig(signum: int) -> bool:
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        return int(libc.prctl(_PR_SET_PDEATHSIG, int(signum), 0, 0, 0)) == 0
    except (OSError, AttributeError):
        return False


def _watch_parent(parent_pid: int, signum: int) -> None:
    while os.getppid() == parent_pid:
        time.sleep(_WATCH_PERIOD_S)
    os.kill(os.getpid(), signum)


def die_with_parent(parent_pid: int, signum: int = PARENT_DIED) -> None:
    """Have ``signum`` delivered to this process when its parent (pid ``parent_pid``) ends, however it ends.

    Call it early in the child, from the main thread (a handler for ``signum`` must be in place:
    :func:`stop_on_signals` with :data:`PARENT_DIED`).
    """
    if not _prctl_pdeathsig(signum):
        threading.Thread(target=_watch_parent, args=(parent_pid, signum), name="hsim-parent-watch",
                         daemon=True).start()
    if os.getppid() != parent_pid:  # it died before the request was made
        os.kill(os.getpid(), signum)


__all__ = ["PARENT_DIED", "REASONS", "STOP_SIGNALS", "die_with_parent", "ignore_stop_signals", "restore_handlers",
           "start_quietly", "stop_on_signals"]
