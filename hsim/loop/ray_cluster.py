"""Where a run's Ray workers live: a local Ray instance or a running cluster, joined for the run's life.

``--ray`` (no address) starts a local Ray instance for the run, with the
dashboard off and as many CPUs as the run has workers, and shuts it down when
the run ends, however it ends. Its actors run at niceness 0, as local
worker processes do (Ray's own default, 15, lets any other process on the
host take their CPU first: a comparison with ``--workers`` would then measure
the host's other load, not Ray). ``--ray auto`` or ``--ray HOST:PORT`` joins a
running cluster (``ray start --head`` / ``ray start --address ...``); leaving it
ends only this run's workers. A process that already called ``ray.init``
(a notebook, a test) keeps its instance: the run uses it and leaves it up.

Ray is an optional extra (``pip install -e ".[ray]"``): nothing imports it
until a run asks for it, and without it ``--ray`` fails in one line naming the
install command (:class:`hsim.errors.RayNotInstalled`).
"""

from __future__ import annotations

import logging
import math
import signal
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from types import ModuleType
from typing import Any

from hsim.errors import InvalidConfig, RayClusterError, RayNotInstalled
from hsim.signals import STOP_SIGNALS, stops_held

#: ``--ray`` without an address: a local Ray instance of the run's own (Ray's own word for it).
LOCAL = "local"
#: Niceness of a local instance's worker processes: the driver's and local workers' own (Ray's default is 15).
#: A cluster's is set where it is started: ``RAY_worker_niceness=0 ray start ...``.
WORKER_NICENESS = 0
INSTALL_HINT = 'pip install -e ".[ray]"'


@dataclass(frozen=True)
class RayConfig:
    """Where a run's episodes go when they run on Ray.

    Attributes:
        address: run the workers as Ray actors: without ADDRESS on a local Ray instance started for the run
            (dashboard off, one CPU per worker), 'auto' or HOST:PORT on a running cluster (ray start);
            --workers is then the number of actors (at most one per episode and per CPU of the cluster).
        gpus_per_worker: GPUs Ray reserves for each worker (default 0: a run asks for no GPU, and its
            workers run inference on the CPU whatever --device says).
    """

    address: str = field(default=LOCAL, metadata={"flag": "--ray", "optional_value": True,
                                                      "metavar": "ADDRESS"})
    gpus_per_worker: float = field(default=0.0, metadata={"flag": "--ray-gpus-per-worker", "metavar": "GPUS"})

    def __post_init__(self) -> None:
        if not isinstance(self.address, str) or not self.address.strip():
            raise InvalidConfig(f"--ray address must be 'auto', HOST:PORT or nothing, got {self.address!r}")
        if not (math.isfinite(self.gpus_per_worker) and self.gpus_per_worker >= 0):
            raise InvalidConfig(f"--ray-gpus-per-worker must be >= 0, got {self.gpus_per_worker!r}")

    @property
    def starts_local(self) -> bool:
        """Whether the run starts a Ray instance of its own (else it joins a running one)."""
        return self.address == LOCAL


def import_ray() -> ModuleType:
    """The ``ray`` module; :class:`RayNotInstalled` (one line with the install command) without the extra."""
    try:
        import ray
    except ImportError:
        raise RayNotInstalled(f"--ray needs Ray, which is not installed: {INSTALL_HINT}") from None
    return ray


@contextmanager
def ray_session(config: RayConfig, num_cpus: int) -> Iterator[ModuleType]:
    """Ray, initialised for the block: a local instance with ``num_cpus`` CPUs, or the cluster joined.

    The run's own SIGINT / SIGTERM handlers stay in place (``ray.init`` installs its own for SIGTERM; a stop
    that arrives while it starts is held and delivered to the run's handler right after). Shut down on exit.
    """
    ray = import_ray()
    if ray.is_initialized():  # the caller's own instance: used, left up
        yield ray
        return
    kwargs: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False, "logging_level": logging.ERROR}
    if config.starts_local:
        kwargs |= {"address": LOCAL, "num_cpus": int(num_cpus),
                   "_system_config": {"worker_niceness": WORKER_NICENESS}}
    else:
        kwargs["address"] = config.address
    handlers = {s: signal.getsignal(s) for s in STOP_SIGNALS}
    try:
        with stops_held(STOP_SIGNALS):  # (a stop held meanwhile is raised on leaving, to the run's handler)
            try:
                ray.init(**kwargs)
            except (ConnectionError, ValueError, RuntimeError) as exc:
                where = ("start a local Ray instance" if config.starts_local
                         else f"join the Ray cluster at {config.address}")
                first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
                raise RayClusterError(f"could not {where}: {first}") from None
            finally:
                for s, h in handlers.items():
                    signal.signal(s, h)
        yield ray
    finally:
        with _suppress_all():
            ray.shutdown()  # a local instance's processes end here; a cluster's actors of this run end too


@contextmanager
def _suppress_all() -> Iterator[None]:
    try:
        yield
    except Exception:  # noqa: BLE001 (a shutdown that fails leaves nothing to do)
        pass


def cluster_cpus(ray: ModuleType) -> int:
    """The CPUs of the Ray instance joined (every node together)."""
    return int(ray.cluster_resources().get("CPU", 0))


__all__ = ["INSTALL_HINT", "LOCAL", "RayConfig", "cluster_cpus", "import_ray", "ray_session"]
