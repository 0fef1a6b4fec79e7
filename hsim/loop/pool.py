"""What a pool of episode runners is, whatever carries the episodes: the seeds handed out one at a time, an
episode whose runner died run again once, then recorded as ``worker_died``, and every finished entry kept
until the run took it.

Two transports derive from :class:`EpisodePool`: local processes (:class:`hsim.loop.workers.WorkerPool`) and
Ray actors (:class:`hsim.loop.ray_pool.RayPool`). A transport starts runners, hands one a task, waits for what
its runners send and says how a runner ended; the bookkeeping here is the same for both.
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

from hsim.errors import WorkerFailed
from hsim.failures import FailureKind
from hsim.loop.config import RunConfig
from hsim.loop.stats import EpisodeStats

#: Tries of one episode before it is recorded as ``worker_died``.
MAX_TRIES = 2
#: How long a stop waits for the runners in an episode to close their files before they are killed, s.
STOP_TIMEOUT_S = 30.0


def worker_died_entry(seed: int, exits: list[str], wall_s: float, mcap: Path | None) -> dict[str, Any]:
    """The summary.json entry of an episode whose worker died on each of its :data:`MAX_TRIES` tries.

    Args:
        exits: how each try's worker ended, e.g. ``"killed by SIGKILL"``.
        wall_s: the tries' wall time together.
        mcap: what reached the run folder of its file, if anything (``hsim inspect`` reports it truncated).
    """
    return {
        "seed": seed,
        "success": False,
        "wall_s": round(wall_s, 3),
        "sim_s": 0.0,
        "mcap": None if mcap is None else str(mcap),
        "failure": f"the worker process running the episode died on each of its {MAX_TRIES} tries "
                   f"({', '.join(exits)})",
        "failure_kind": FailureKind.WORKER_DIED.value,
        "stats": EpisodeStats().as_dict(),
    }


def drain_unreported(unreported: deque[dict[str, Any]]) -> Iterator[dict[str, Any]]:
    """Hand the runner each finished entry, removing it only once the runner asked for the next one: a stop
    that lands meanwhile finds it still there, and the pool's ``stop`` returns it (the runner drops a seed it
    already listed)."""
    while unreported:
        yield unreported[0]
        unreported.popleft()


class SeedFeed:
    """Tasks ``(seed, attempt)`` for a pool's idle runners: a runner's reserved retry first, else the next seed,
    drawn one at a time (so that the seeds stay lazy)."""

    def __init__(self, seeds: Iterable[int]) -> None:
        self._seeds = iter(seeds)
        self.more = True
        """Whether seeds may remain undrawn."""

    def task_for(self, slot: Any) -> tuple[int, int] | None:
        """The task for ``slot`` (a runner with ``ready``, ``task`` and ``reserved``), or None: busy, booting, or
        nothing left to run."""
        if not slot.ready or slot.task is not None:
            return None
        if slot.reserved is not None:
            return slot.reserved
        if not self.more:
            return None
        seed = next(self._seeds, None)
        if seed is None:
            self.more = False
            return None
        return (seed, 1)

    def finished(self, slots: Iterable[Any]) -> bool:
        """Whether every seed was drawn and no slot holds or awaits a task."""
        return not self.more and not any(s.task or s.reserved for s in slots)


@dataclass
class _Tries:
    """How the runners of one seed's tries ended, and their wall time together."""

    exits: list[str] = field(default_factory=list)
    wall_s: float = 0.0


class EpisodePool:
    """The runners of one run, as the runner (:func:`hsim.loop.runner.run_episodes`) sees them.

    A transport fills in :meth:`_start`, :meth:`_slots`, :meth:`_dispatch`, :meth:`_serve_ready` (wait for what
    runners sent; yield entries; call :meth:`_runner_ended` for one that ended), :meth:`stop` and
    :meth:`close`. A slot is the transport's record of one runner, with ``ready``, ``task`` (the ``(seed,
    attempt)`` it runs), ``reserved`` (the retry it runs once ready) and ``started_s``.
    """

    #: the error's line when runners keep ending before they are ready
    BOOT_DEATHS_MESSAGE: ClassVar[str] = "workers keep ending while they start ({how})"

    def __init__(self, config: RunConfig, on_note: Callable[[str], None] | None = None) -> None:
        self._config = config
        self._on_note = on_note
        self._size = 0
        self._tries: dict[int, _Tries] = {}
        self._boot_deaths = 0
        self._unreported: deque[dict[str, Any]] = deque()  # finished, not yet taken by the runner

    # -- what a transport provides ------------------------------------------------------
    def _start(self, reserved: tuple[int, int] | None = None) -> None:
        raise NotImplementedError

    def _slots(self) -> list[Any]:
        raise NotImplementedError

    def _dispatch(self, slot: Any, task: tuple[int, int]) -> None:
        raise NotImplementedError

    def _serve_ready(self, more: bool) -> Iterator[dict[str, Any]]:
        raise NotImplementedError

    def _died_mcap(self, seed: int) -> Path | None:
        """What reached the run folder of the file of an episode whose runners all died (None: nothing)."""
        return None

    def stop(self, signum: int, timeout_s: float = STOP_TIMEOUT_S) -> list[dict[str, Any]]:
        raise NotImplementedError

    def close(self) -> None:
        raise NotImplementedError

    # -- the bookkeeping ----------------------------------------------------------------
    def _note(self, line: str) -> None:
        if self._on_note:
            self._on_note(line)

    def run(self, seeds: Iterator[int]) -> Iterator[dict[str, Any]]:
        """Each episode's summary.json entry as it finishes (in the order they finish)."""
        feed = SeedFeed(seeds)
        while True:
            self._dispatch_idle(feed)
            if feed.finished(self._slots()):
                return
            self._unreported.extend(self._serve_ready(feed.more))
            self._dispatch_idle(feed)  # a free runner gets its next seed before the runner handles these entries
            yield from drain_unreported(self._unreported)

    def _dispatch_idle(self, feed: SeedFeed) -> None:
        for slot in self._slots():
            task = feed.task_for(slot)
            if task is not None:
                slot.task, slot.reserved, slot.started_s = task, None, time.perf_counter()
                self._dispatch(slot, task)

    def _finished(self, seed: int) -> None:
        """A try of ``seed`` ended with an entry: no retry bookkeeping is left for it."""
        self._tries.pop(seed, None)

    def _runner_ended(self, slot: Any, how: str, more: bool) -> Iterator[dict[str, Any]]:
        """``slot``'s runner ended (``how``: e.g. ``"killed by SIGKILL"``), already removed by the transport: a
        fresh one takes its place; its episode runs again once, then is recorded as ``worker_died``."""
        if not slot.ready:
            self._boot_deaths += 1
            if self._boot_deaths > self._size:
                raise WorkerFailed(self.BOOT_DEATHS_MESSAGE.format(how=how))
        if slot.task is None:  # idle or booting: its place is taken, with the retry it was to run, if any
            if slot.reserved is not None or more:
                self._start(reserved=slot.reserved)
            return
        seed, attempt = slot.task
        tries = self._tries.setdefault(seed, _Tries())
        tries.exits.append(how)
        tries.wall_s += time.perf_counter() - slot.started_s
        if attempt < MAX_TRIES:
            self._note(f"the worker running seed {seed} died ({how}); running it again in a fresh worker")
            self._start(reserved=(seed, attempt + 1))
            return
        del self._tries[seed]
        self._note(f"the worker running seed {seed} died again ({how}); seed {seed} is recorded as "
                   f"{FailureKind.WORKER_DIED.value}")
        if more:
            self._start()
        yield worker_died_entry(seed, tries.exits, tries.wall_s, self._died_mcap(seed))

    def __enter__(self) -> EpisodePool:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


__all__ = ["EpisodePool", "MAX_TRIES", "STOP_TIMEOUT_S", "SeedFeed", "drain_unreported", "worker_died_entry"]
