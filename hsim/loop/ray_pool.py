"""A run's workers as Ray actors: :class:`RayPool`, with :class:`hsim.loop.workers.WorkerPool`'s interface and meaning.

Each worker is an actor (:class:`EpisodeActor`, one CPU, ``--ray-gpus-per-worker``
GPUs) that builds its :class:`~hsim.loop.episode.Resources` once (scene,
renderer, controllers, policy with one torch thread, so an outcome never
depends on where the actor runs) and then runs the seeds the driver hands it,
one task per seed; the driver takes a seed from the stream only when an actor
is free and yields each entry as it finishes, so the runner's progress bar,
per-episode lines and summary.json are those of any other run. Ray schedules
the actors; nothing here chooses nodes.

Outputs on the driver: an actor writes each episode's MCAP file to a temporary
folder of its own (``$TMPDIR/hsim-ray-<pid>-*``, on its node's disk), and the
episode's task returns the file's bytes with its entry; Ray carries them
through its object store (shared memory on the same node, the object manager
between nodes) and the driver writes them to ``--out`` under a temporary name,
renamed into place. So workers need no shared filesystem; the cost is one copy
of each file through the object store and one write on the driver (an oracle
episode's file is about 1.5 MB; ``benchmarks/ray_throughput.py`` measures the
run). The scene, task file and checkpoint are read on the worker's node from
the same path as on the driver.

Faults, as with local processes (:mod:`hsim.loop.workers`):

- an actor that dies in an episode (killed, a segfault, out of memory, its
  node lost): a fresh actor runs that seed again, once; a second death records
  the episode as :attr:`~hsim.failures.FailureKind.WORKER_DIED`. Its partial
  file stayed on the dead actor's disk: nothing partial reaches ``--out``;
- an error an actor reports (an :class:`~hsim.errors.HsimError`, a bug): raised
  on the driver;
- :meth:`RayPool.stop` (the driver's SIGINT or SIGTERM): every actor in an
  episode is told to stop (its ``stop`` method runs beside the episode and
  raises the signal's :class:`~hsim.errors.SignalInterrupt` in the episode's
  thread), so the episode closes its file as interrupted naming the signal, and
  that file is delivered to ``--out`` unlisted, as a local worker's is; entries
  that finish meanwhile are still returned; then every actor is ended and the
  local Ray instance, if the run started one, is shut down.

The test hook ``HSIM_TEST_CRASH_SEEDS`` (:data:`hsim.loop.workers.CRASH_ENV`)
works on actors too.
"""

from __future__ import annotations

import ctypes
import dataclasses
import os
import shutil
import signal
import socket
import tempfile
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import ExitStack, suppress
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

from hsim.errors import HsimError, RayClusterError, SignalInterrupt, WorkerFailed
from hsim.loop.config import RunConfig
from hsim.loop.ray_cluster import RayConfig, cluster_cpus, import_ray, ray_session
from hsim.loop.pool import STOP_TIMEOUT_S, EpisodePool
from hsim.loop.workers import crash_for_test

ray = import_ray()

#: torch threads of every actor: fixed, so that results never depend on the node an actor lands on.
ACTOR_THREADS = 1
#: Prefix of an actor's temporary folder (``hsim-ray-<pid>-...``).
TEMP_PREFIX = "hsim-ray-"
_WAIT_S = 0.25  # ray.wait's timeout: how soon the driver's stop handler gets to run


# -- the actor --------------------------------------------------------------------------------


def _stop_exception(signum: int) -> type[SignalInterrupt]:
    """A :class:`SignalInterrupt` class for ``signum`` that takes no arguments (an async exception is a class)."""

    class StopRequested(SignalInterrupt):
        def __init__(self) -> None:
            super().__init__(signum)

    return StopRequested


def _remove_stale_folders(root: Path) -> None:
    """Remove the temporary folders of actors that died on this host (their pid is gone)."""
    for d in root.glob(f"{TEMP_PREFIX}*-*"):
        pid = d.name[len(TEMP_PREFIX):].split("-")[0]
        if pid.isdigit() and not Path(f"/proc/{pid}").exists():
            shutil.rmtree(d, ignore_errors=True)


@ray.remote(concurrency_groups={"control": 1})
class EpisodeActor:
    """One worker: the run's resources, built once, and one episode at a time (see the module's docstring).

    Args:
        config: the run (its ``out_dir`` is the driver's; the actor writes to a folder of its own).
        gpus: GPUs Ray reserved for it (0: inference on the CPU).
    """

    def __init__(self, config: RunConfig, gpus: float) -> None:
        self._lock = threading.Lock()
        self._busy: int | None = None  # the thread id of the episode under way
        self._resources = None
        self._config = config
        self._gpus = gpus
        root = Path(tempfile.gettempdir())
        _remove_stale_folders(root)
        self._tmp = Path(tempfile.mkdtemp(prefix=f"{TEMP_PREFIX}{os.getpid()}-", dir=root))

    def ready(self) -> dict[str, Any]:
        """Build the resources; where it runs and how long that took (raises what the start-up raised).

        Here, not in ``__init__``: the renderer's GL context belongs to the thread that makes it, and the
        episodes run in this method's thread (the actor's default concurrency group), not the main one.
        """
        from hsim.loop.episode import Resources
        from hsim.policies.registry import load_policy

        t0 = time.perf_counter()  # (no torch import here: a learned policy sets its own threads, an oracle needs none)
        config = self._config
        self._config = dataclasses.replace(config, out_dir=self._tmp, ray=None, log_process=False, resume=False,
                                           overwrite=False)
        scene = self._config.load_scene()
        policy = load_policy(config.perception, config.checkpoint, scene.task, num_threads=ACTOR_THREADS,
                             rigid_pairs=config.rigid_pairs, device=config.device if self._gpus else "cpu")
        self._resources = Resources(self._config, scene, policy)
        return {"pid": os.getpid(), "host": socket.gethostname(), "boot_s": time.perf_counter() - t0,
                "folder": str(self._tmp)}

    def run(self, seed: int, attempt: int) -> tuple[str, Any, bytes | None]:
        """``("done", entry, mcap bytes)`` or, stopped by :meth:`stop`, ``("interrupted", seed, mcap bytes)``."""
        from hsim.loop.episode import run_episode

        crash_for_test(seed, attempt)
        entry = None
        try:
            with self._lock:
                self._busy = threading.get_ident()
            try:
                entry = run_episode(self._config, seed, self._resources)
            finally:
                with self._lock:
                    self._busy = None  # no stop lands after this
        except KeyboardInterrupt:  # stop(): the episode closed its file as interrupted
            if entry is None:
                return "interrupted", seed, self._take(seed)
        return "done", entry, self._take(seed)

    @ray.method(concurrency_group="control")
    def stop(self, signum: int) -> bool:
        """Raise ``signum``'s :class:`SignalInterrupt` in the episode under way (once); False if there is none."""
        with self._lock:
            if self._busy is None:
                return False
            ctypes.pythonapi.PyThreadState_SetAsyncExc(ctypes.c_ulong(self._busy),
                                                       ctypes.py_object(_stop_exception(signum)))
            self._busy = None
            return True

    def close(self) -> None:
        """Close the resources and remove the temporary folder."""
        if self._resources is not None:
            with suppress(Exception):
                self._resources.close()
            self._resources = None
        shutil.rmtree(self._tmp, ignore_errors=True)

    def _take(self, seed: int) -> bytes | None:
        """The episode's file, read and removed from the actor's folder (None without logging)."""
        path = self._tmp / f"episode_{seed}.mcap"
        if not path.exists():
            return None
        data = path.read_bytes()
        path.unlink()
        return data


# -- the driver ---------------------------------------------------------------------------------


@dataclass
class _Actor:
    handle: Any
    boot: Any  # the ready() reference until it answers, then None
    ready: bool = False
    task: tuple[int, int] | None = None  # (seed, try) it runs
    ref: Any = None  # that task's reference
    reserved: tuple[int, int] | None = None  # the retry it runs once ready
    started_s: float = 0.0
    info: dict[str, Any] = field(default_factory=dict)


def _describe_death(exc: BaseException) -> str:
    """How an actor ended, as far as the driver can tell (Ray does not pass on a remote process's exit signal)."""
    return "its node died" if isinstance(exc, getattr(ray.exceptions, "NodeDiedError", ())) else "the Ray actor died"


class RayPool(EpisodePool):
    """The Ray actors of one run (see the module's docstring); the interface of :class:`~hsim.loop.workers.WorkerPool`.

    Args:
        config: the run (``config.ray`` says where Ray is).
        workers: how many actors (clamped to the cluster's CPUs, with a line to ``on_note``).
        on_note: where a line goes when an actor dies or the count is clamped (None: nowhere).
    """

    BOOT_DEATHS_MESSAGE: ClassVar[str] = "Ray workers keep ending while they start ({how}); run without --ray to see why"

    def __init__(self, config: RunConfig, workers: int, on_note: Callable[[str], None] | None = None) -> None:
        super().__init__(config, on_note)
        self._ray_config: RayConfig = config.ray or RayConfig()
        self._actors: list[_Actor] = []
        self.boot_s: list[float] = []  # each actor's start-up (resources built), as it reported it
        self._stack = ExitStack()
        try:
            self._stack.enter_context(ray_session(self._ray_config, num_cpus=workers))
            cpus = cluster_cpus(ray)
            if cpus < 1:
                raise RayClusterError(f"the Ray cluster at {self._ray_config.address} has no CPU for a worker "
                                      f"(ray start --num-cpus N on a node)")
            if workers > cpus:
                self._note(f"--workers {workers} clamped to {cpus} (one Ray worker per CPU of the cluster)")
                workers = cpus
            self._size = workers
            for _ in range(workers):
                self._start()
        except BaseException:  # (a Ctrl-C while they start): none may be left behind
            self.close()
            raise

    def _start(self, reserved: tuple[int, int] | None = None) -> None:
        options: dict[str, Any] = {"num_cpus": 1, "max_restarts": 0, "max_task_retries": 0}
        if self._ray_config.gpus_per_worker:
            options["num_gpus"] = self._ray_config.gpus_per_worker
        handle = EpisodeActor.options(**options).remote(self._config, self._ray_config.gpus_per_worker)
        self._actors.append(_Actor(handle, handle.ready.remote(), reserved=reserved))

    # -- running ------------------------------------------------------------------
    def _slots(self) -> list[_Actor]:
        return self._actors

    def _serve_ready(self, more: bool) -> Iterator[dict[str, Any]]:
        waiting = {(a.boot if a.boot is not None else a.ref): a for a in self._actors
                   if a.boot is not None or a.ref is not None}
        done, _ = ray.wait(list(waiting), num_returns=1, timeout=_WAIT_S)
        for ref in done:
            yield from self._service(waiting[ref], ref, more)

    def _dispatch(self, a: _Actor, task: tuple[int, int]) -> None:
        a.ref = a.handle.run.remote(*task)

    def _service(self, a: _Actor, ref: Any, more: bool) -> Iterator[dict[str, Any]]:
        booting = a.boot is not None
        try:
            result = ray.get(ref)
        except ray.exceptions.RayTaskError as exc:  # an error it raised: the run's, as in a serial run
            cause = exc.cause
            if isinstance(cause, HsimError) or not isinstance(cause, BaseException):
                raise cause if isinstance(cause, BaseException) else WorkerFailed(str(exc)) from None
            raise cause from None
        except ray.exceptions.RayActorError as exc:  # it died
            with suppress(Exception):
                ray.kill(a.handle)
            self._actors.remove(a)
            yield from self._runner_ended(a, _describe_death(exc), more)
            return
        if booting:
            a.boot, a.ready, a.info = None, True, result
            self.boot_s.append(float(result["boot_s"]))
            return
        kind, payload, blob = result
        a.task, a.ref = None, None
        if kind == "done":
            self._finished(payload["seed"])
            yield self._deliver(payload, blob)

    def _deliver(self, entry: dict[str, Any], blob: bytes | None) -> dict[str, Any]:
        """The entry, its file written to the driver's run folder."""
        path = self._write(entry["seed"], blob)
        return {**entry, "mcap": None if path is None else str(path)}

    def _write(self, seed: int, blob: bytes | None) -> Path | None:
        if blob is None:
            return None
        path = self._config.out_dir / f"episode_{seed}.mcap"
        tmp = path.with_name(f".{path.name}.part")
        try:
            tmp.write_bytes(blob)
            tmp.replace(path)
        finally:
            tmp.unlink(missing_ok=True)
        return path

    # -- stopping -----------------------------------------------------------------
    def stop(self, signum: int = signal.SIGTERM, timeout_s: float = STOP_TIMEOUT_S) -> list[dict[str, Any]]:
        """Stop every actor: those in an episode with ``signum`` (its file closes as interrupted and is written to
        the run folder, unlisted); returns the entries of episodes that finished meanwhile. Idempotent."""
        late: list[dict[str, Any]] = list(self._unreported)
        self._unreported.clear()
        busy = [a for a in self._actors if a.ref is not None]
        for a in busy:
            with suppress(Exception):
                a.handle.stop.remote(int(signum))
        pending = {a.ref: a for a in busy}
        deadline = time.monotonic() + timeout_s
        while pending and time.monotonic() < deadline:
            done, _ = ray.wait(list(pending), num_returns=len(pending), timeout=max(0.0, deadline - time.monotonic()))
            for ref in done:
                pending.pop(ref)
                with suppress(Exception):
                    kind, payload, blob = ray.get(ref)
                    if kind == "done":
                        late.append(self._deliver(payload, blob))
                    else:
                        self._write(payload, blob)  # the interrupted episode's file, as a local worker leaves it
        self._end_actors()
        return late

    def _end_actors(self) -> None:
        actors, self._actors = self._actors, []
        closing = []
        for a in actors:
            if a.ready and a.ref is None:
                with suppress(Exception):
                    closing.append(a.handle.close.remote())
        if closing:
            with suppress(Exception):
                ray.wait(closing, num_returns=len(closing), timeout=5.0)
        for a in actors:
            with suppress(Exception):
                ray.kill(a.handle)

    def close(self) -> None:
        """End whatever still runs (SIGTERM to episodes under way) and leave Ray (a local instance shuts down)."""
        try:
            if self._actors:
                self.stop()
        finally:
            self._stack.close()



__all__ = ["ACTOR_THREADS", "EpisodeActor", "RayPool", "TEMP_PREFIX"]
