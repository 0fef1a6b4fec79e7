"""Independent jobs (a study's cells) as Ray tasks: :func:`ray_map`, a map that yields results as they finish.

``hsim study --ray`` hands :func:`perception.studies.study.run_study` this map in place
of its serial one: each cell (train one model on one stage, test it) is a
task of one CPU (and ``--ray-gpus-per-worker`` GPUs); arguments that many
cells share (the training and test sets) go into Ray's object store once.
The driver writes each cell's cache file and the report as the cells finish,
as a serial study does, so an interrupted study resumes the same way. On
Ctrl-C the tasks still running are cancelled (their processes end) and the
local Ray instance, if the run started one, is shut down.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from typing import Any

from hsim.loop.ray_cluster import RayConfig, ray_session
from hsim.signals import restore_handlers, stop_on_signals

_WAIT_S = 0.25


def _call(fn: Callable[..., Any], threads: int, kwargs: dict[str, Any], *args: Any) -> Any:
    import torch

    torch.set_num_threads(threads)  # fixed, so that a result never depends on the node a task lands on
    return fn(*args, **kwargs)


@contextmanager
def ray_map(config: RayConfig, num_cpus: int, threads: int = 1) -> Iterator[Callable[..., Iterator[Any]]]:
    """A map over Ray for the block: ``map(fn, calls, **kwargs)`` yields ``fn(*call, **kwargs)`` as each finishes.

    Args:
        config: where Ray is (a local instance of ``num_cpus`` CPUs, or a cluster).
        threads: torch threads of every task.
    """
    with ray_session(config, num_cpus=num_cpus) as ray:
        remote = ray.remote(_call).options(num_cpus=1, num_gpus=config.gpus_per_worker or 0, max_retries=1)

        def run(fn: Callable[..., Any], calls: Sequence[tuple[Any, ...]], **kwargs: Any) -> Iterator[Any]:
            shared: dict[int, Any] = {}  # one object-store copy of an argument many calls share

            def ref(x: Any) -> Any:
                if isinstance(x, (int, float, str, bool, type(None))):
                    return x
                if id(x) not in shared:
                    shared[id(x)] = (x, ray.put(x))
                return shared[id(x)][1]

            fn_ref = ray.put(fn)
            # (references as top-level arguments: Ray hands the task their values)
            pending = [remote.remote(fn_ref, threads, kwargs, *(ref(a) for a in call)) for call in calls]
            previous = stop_on_signals()  # Ctrl-C and SIGTERM: cancel what still runs, then unwind
            try:
                while pending:
                    done, pending = ray.wait(pending, num_returns=1, timeout=_WAIT_S)
                    for r in done:
                        yield ray.get(r)
            finally:
                for r in pending:
                    try:
                        ray.cancel(r, force=True)
                    except Exception:  # noqa: BLE001 (already finished)
                        pass
                restore_handlers(previous)

        yield run


__all__ = ["ray_map"]
