"""A run's worker processes: episodes on N processes that keep their resources, outlive a worker's death and stop
cleanly however the run stops.

Each worker (a ``spawn`` process, started deaf to Ctrl-C by
:func:`hsim.signals.start_quietly`) builds its :class:`~hsim.loop.episode.Resources`
once (scene, renderer, controllers, policy), says it is ready, then runs the
seeds the parent hands it one at a time through its own pipe and sends back
each summary.json entry. Per-seed outcomes are those of a serial run. The
parent (:class:`WorkerPool`) waits on every pipe and every process at once:

- an entry: it is the run's; that worker gets the next seed (seeds are taken
  from the stream only when a worker is free, so they stay lazy);
- a worker's death in an episode (killed, a segfault, out of memory): a fresh
  worker replaces it and runs that seed again, once; a second death records
  the episode as :attr:`~hsim.failures.FailureKind.WORKER_DIED` (its MCAP file,
  if one was started, is what reached the disk: ``hsim inspect`` reports it
  truncated). The other seeds go on;
- an error a worker reports (an :class:`~hsim.errors.HsimError`, a bug): raised
  in the parent, as a serial run raises it;
- :meth:`WorkerPool.stop` (the parent's SIGINT or SIGTERM, an error): every
  worker in an episode gets the parent's signal and unwinds as a serial run
  does, closing its MCAP file as interrupted with the signal's name; idle and
  booting workers get SIGTERM; entries that arrive meanwhile are still
  returned; a worker left after ``timeout_s`` is killed;
- the parent's death, even by SIGKILL: every worker gets
  :data:`hsim.signals.PARENT_DIED` (:func:`hsim.signals.die_with_parent`),
  closes its episode as interrupted and exits; it sends nothing more.

A worker prints nothing of its own: a stop is no error, and an error goes to
the parent.

Test hook: ``HSIM_TEST_CRASH_SEEDS="SEED[:N],..."`` makes a worker
``os._exit(1)`` at the start of the first N tries of SEED (of every try
without ``:N``), as a worker that dies would. Only the tests set it.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import pickle
import signal
import time
import traceback
from collections.abc import Callable, Iterator
from contextlib import suppress
from dataclasses import dataclass
from multiprocessing.connection import Connection, wait
from pathlib import Path
from typing import Any, ClassVar

from hsim.errors import HsimError
from hsim.loop.config import RunConfig
from hsim.loop.pool import MAX_TRIES, STOP_TIMEOUT_S, EpisodePool, worker_died_entry
from hsim.signals import PARENT_DIED, STOP_SIGNALS, die_with_parent, ignore_stop_signals, start_quietly, stop_on_signals

#: The test hook's environment variable (see the module's docstring).
CRASH_ENV = "HSIM_TEST_CRASH_SEEDS"


# -- the worker ---------------------------------------------------------------------------


def crash_for_test(seed: int, attempt: int) -> None:
    """The test hook (see the module's docstring): ``os._exit(1)`` if ``CRASH_ENV`` asks it of this try."""
    for item in os.environ.get(CRASH_ENV, "").split(","):
        s, _, n = item.strip().partition(":")
        with suppress(ValueError):
            if s and int(s) == seed and (not n or attempt <= int(n)):
                os._exit(1)


def _report(conn: Connection, seed: int | None, exc: BaseException) -> None:
    """Send an error to the parent, picklable or not."""
    tb = traceback.format_exc()
    try:
        blob = pickle.dumps(exc)
        pickle.loads(blob)
    except Exception:
        blob = pickle.dumps(RuntimeError(f"{type(exc).__name__}: {exc}"))
    with suppress(OSError):
        conn.send(("error", seed, blob, tb))


def _work(config: RunConfig, conn: Connection) -> None:
    """Resources, then seeds until told to stop (``None``); an error goes to the parent."""
    from hsim.loop.episode import Resources, run_episode

    resources = None
    seed: int | None = None
    try:
        resources = Resources(config)
        conn.send(("ready",))
        while (task := conn.recv()) is not None:
            seed, attempt = task
            crash_for_test(seed, attempt)
            entry = run_episode(config, seed, resources)
            conn.send(("done", seed, entry))
            seed = None
    except (EOFError, BrokenPipeError, ConnectionResetError):
        pass  # the parent is gone
    except Exception as exc:
        _report(conn, seed, exc)
    finally:
        if resources is not None:
            with suppress(Exception):
                resources.close()


def _serve(config: RunConfig, conn: Connection, parent_pid: int) -> None:
    """A worker's life: :func:`_work` until told to stop, stopped by a signal or orphaned; it prints nothing."""
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    try:
        stop_on_signals((*STOP_SIGNALS, PARENT_DIED))
        die_with_parent(parent_pid)  # (raises at once if the parent is already gone)
        _work(config, conn)
    except KeyboardInterrupt:
        pass  # a stop: the episode's log was closed as interrupted on the way out
    finally:
        while True:  # nothing may interrupt the way out (and print a traceback there)
            try:
                ignore_stop_signals()
                break
            except KeyboardInterrupt:  # (the stop arrived on the way out: e.g. SIGTERM just after a None)
                continue


# -- the parent -----------------------------------------------------------------------------


def _drain(conn: Connection) -> tuple[list[tuple], bool]:
    """The messages ``conn`` holds now, and whether it is still open (False: the worker's end closed or broke)."""
    messages: list[tuple] = []
    try:
        while conn.poll():
            messages.append(conn.recv())
    except (EOFError, OSError, pickle.UnpicklingError):
        return messages, False
    return messages, True


class _RemoteTraceback(Exception):
    """A worker's traceback, chained to the error it reported."""

    def __str__(self) -> str:
        return "\n" + str(self.args[0])


def _describe_exit(code: int | None) -> str:
    if code is not None and code < 0:
        with suppress(ValueError):
            return f"killed by {signal.Signals(-code).name}"
    return f"exit code {code}"


@dataclass
class _Worker:
    process: Any
    conn: Connection
    ready: bool = False
    task: tuple[int, int] | None = None  # (seed, try) it runs
    reserved: tuple[int, int] | None = None  # the retry it runs once ready
    started_s: float = 0.0


class WorkerPool(EpisodePool):
    """The worker processes of one run (see the module's docstring).

    Args:
        config: the run (each worker builds its resources from it).
        workers: how many processes.
        on_note: where a line goes when a worker dies (None: nowhere).
    """

    BOOT_DEATHS_MESSAGE: ClassVar[str] = ("worker processes keep ending while they start ({how}); run with "
                                          "--workers 1 to see why")

    def __init__(self, config: RunConfig, workers: int, on_note: Callable[[str], None] | None = None) -> None:
        super().__init__(config, on_note)
        self._size = workers
        self._ctx = mp.get_context("spawn")
        self._workers: list[_Worker] = []
        try:
            for _ in range(workers):
                self._start()
        except BaseException:  # (a Ctrl-C while they start): none may be left behind
            self.stop()
            raise

    def _start(self, reserved: tuple[int, int] | None = None) -> None:
        parent_conn, child_conn = self._ctx.Pipe(duplex=True)
        proc = self._ctx.Process(target=_serve, args=(self._config, child_conn, os.getpid()), name="hsim-worker",
                                 daemon=True)
        self._workers.append(_Worker(proc, parent_conn, reserved=reserved))  # listed first: stop() finds it
        try:
            start_quietly(proc)
        finally:
            child_conn.close()

    # -- running ------------------------------------------------------------------
    def _slots(self) -> list[_Worker]:
        return self._workers

    def _serve_ready(self, more: bool) -> Iterator[dict[str, Any]]:
        objects = [w.conn for w in self._workers] + [w.process.sentinel for w in self._workers]
        ready = set(wait(objects))
        for w in list(self._workers):
            if w.conn in ready or w.process.sentinel in ready:
                yield from self._service(w, more)

    def _dispatch(self, w: _Worker, task: tuple[int, int]) -> None:
        with suppress(OSError):  # it just died: its sentinel says so next
            w.conn.send(task)

    def _service(self, w: _Worker, more: bool) -> Iterator[dict[str, Any]]:
        """Read what ``w`` sent; if it died, retry or record its episode."""
        messages, alive = _drain(w.conn)
        for msg in messages:
            entry = self._message(w, msg)
            if entry is not None:
                yield entry
        if alive and w.process.is_alive():
            return
        w.process.join(5.0)
        if w.process.is_alive():  # its pipe broke but it lives on: it is of no use
            w.process.kill()
            w.process.join(5.0)
        w.conn.close()
        self._workers.remove(w)
        yield from self._runner_ended(w, _describe_exit(w.process.exitcode), more)

    def _message(self, w: _Worker, msg: tuple) -> dict[str, Any] | None:
        kind = msg[0]
        if kind == "ready":
            w.ready = True
        elif kind == "done":
            w.task = None
            self._finished(msg[1])
            return msg[2]
        elif kind == "error":
            _, _seed, blob, tb = msg
            w.task = None
            exc = pickle.loads(blob)
            if isinstance(exc, HsimError):
                raise exc
            raise exc from _RemoteTraceback(tb)
        return None

    def _died_mcap(self, seed: int) -> Path | None:
        mcap = self._config.out_dir / f"episode_{seed}.mcap"
        return mcap if self._config.log and mcap.exists() else None

    # -- stopping -----------------------------------------------------------------
    def stop(self, signum: int = signal.SIGTERM, timeout_s: float = STOP_TIMEOUT_S) -> list[dict[str, Any]]:
        """Stop every worker: those in an episode with ``signum`` (it closes its file as interrupted), the others
        with SIGTERM; returns the entries of episodes that finished meanwhile. Idempotent."""
        late: list[dict[str, Any]] = list(self._unreported)
        self._unreported.clear()
        started = [w for w in self._workers if w.process.pid is not None]
        for w in started:
            if w.process.is_alive():
                with suppress(OSError):
                    w.conn.send(None)  # an idle worker exits when it reads this, a booting one once it boots
                if w.task is not None or not w.ready:
                    with suppress(ProcessLookupError):
                        os.kill(w.process.pid, signum if w.task is not None else signal.SIGTERM)
        deadline = time.monotonic() + timeout_s
        live = {w.process.sentinel: w for w in started}
        readable = {w.conn: w for w in started}
        while live and time.monotonic() < deadline:
            ready = wait([*readable, *live], timeout=max(0.0, deadline - time.monotonic()))
            for obj in ready:
                if obj in live:
                    del live[obj]
                elif obj in readable:
                    messages, open_ = _drain(obj)
                    late += [m[2] for m in messages if m[0] == "done"]
                    if not open_:
                        del readable[obj]
        for w in started:
            if w.process.is_alive():
                w.process.kill()
            w.process.join(5.0)
        for w in self._workers:
            w.conn.close()
        self._workers = []
        return late

    def close(self) -> None:
        """Stop whatever still runs (SIGTERM)."""
        if self._workers:
            self.stop()


__all__ = ["CRASH_ENV", "MAX_TRIES", "WorkerPool", "crash_for_test", "worker_died_entry"]
