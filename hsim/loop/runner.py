"""Runs of many episodes: serially or on a pool of worker processes; summary.json after each.

:func:`run_episodes` runs ``config.episodes`` seeded episodes
(:func:`hsim.loop.episode.run_episode`), streams each finished entry to a
callback, rewrites ``summary.json`` after every episode, and on Ctrl-C or
SIGTERM keeps the finished episodes (:class:`RunInterrupted`).
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import multiprocessing as mp
import os
import signal
import sys
from collections import deque
from collections.abc import Callable, Collection, Iterator
from typing import Any

import numpy as np

from hsim.failures import count_by_kind
from hsim.loop.config import RunConfig, available_cpus
from hsim.loop.episode import Resources, run_episode
from hsim.loop.folder import claim_run_folder, recorded_config
from hsim.policies.registry import load_policy


def _sigterm_to_interrupt(_signum: int, _frame: Any) -> None:
    raise KeyboardInterrupt("SIGTERM")


_WORKER_RESOURCES: Resources | None = None


def _worker_init() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent handles Ctrl-C
    os.environ.setdefault("OMP_NUM_THREADS", "1")


def _worker(args: tuple[RunConfig, int]) -> dict[str, Any]:
    global _WORKER_RESOURCES
    config, seed = args
    if _WORKER_RESOURCES is None:
        import atexit

        _WORKER_RESOURCES = Resources(config)
        atexit.register(_WORKER_RESOURCES.close)
    return run_episode(config, seed, _WORKER_RESOURCES)


def format_episode_line(entry: dict[str, Any]) -> str:
    mark = "ok  " if entry["success"] else "FAIL"
    line = f"seed {entry['seed']:>6}  {mark}  sim {entry['sim_s']:6.2f} s  wall {entry['wall_s']:6.2f} s"
    return line + (f"  {entry['failure']}" if entry["failure"] else "")


def summarize(config: RunConfig, entries: list[dict[str, Any]], interrupted: bool = False) -> dict[str, Any]:
    entries = sorted(entries, key=lambda e: e["seed"])
    n = len(entries)
    successes = sum(int(e["success"]) for e in entries)
    ik = [e["stats"]["ik_time"].get("mean_ms") for e in entries if e["stats"]["ik_time"].get("n")]
    rk = [e["stats"]["ruckig_time"].get("mean_ms") for e in entries if e["stats"]["ruckig_time"].get("n")]
    return {
        "scene": str(config.scene),
        "perception": config.perception,
        "follow_task_order": config.follows_task_order,
        "rigid_pairs": config.rigid_pairs,
        "checkpoint": None if config.checkpoint is None else str(config.checkpoint),
        "calibration": None if config.calibration is None else str(config.calibration),
        "out_dir": str(config.out_dir),
        "episodes": n,
        "episodes_requested": config.episodes,
        "seeds": [config.seed, config.seed + config.episodes - 1],
        "successes": successes,
        "success_rate": successes / n if n else 0.0,
        "interrupted": interrupted,
        "failures_by_kind": count_by_kind([e["failure_kind"] for e in entries]),
        "ik_time_mean_ms": round(float(np.mean(ik)), 3) if ik else None,
        "ruckig_time_mean_ms": round(float(np.mean(rk)), 3) if rk else None,
        "max_ik_pos_err_mm": max((e["stats"]["ik_max_pos_err_mm"] for e in entries), default=None),
        "max_ik_rot_err_deg": max((e["stats"]["ik_max_rot_err_deg"] for e in entries), default=None),
        "max_torque_ratio": max((e["stats"]["max_torque_ratio"] for e in entries), default=None),
        "max_joint_limit_violation_rad": max((e["stats"]["joint_limit_violation_rad"] for e in entries), default=None),
        "any_nan": any(e["stats"]["nan"] for e in entries),
        "config": recorded_config(config),
        "episodes_list": entries,
    }


def _write_summary(config: RunConfig, entries: list[dict[str, Any]], interrupted: bool) -> dict[str, Any]:
    summary = summarize(config, entries, interrupted)
    path = config.out_dir / "summary.json"
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(summary, indent=2))
    tmp.replace(path)
    return summary


def seed_stream(config: RunConfig, skip: Collection[int] = ()) -> Iterator[int]:
    """The run's seeds, SEED..SEED+EPISODES-1 without ``skip``, made one at a time (never a list of them all)."""
    return (s for s in range(config.seed, config.seed + config.episodes) if s not in skip)


def _pooled(pool: Any, config: RunConfig, seeds: Iterator[int], window: int) -> Iterator[dict[str, Any]]:
    """Episodes on the pool in seed order, with at most ``window`` submitted ahead (the seeds stay lazy)."""
    pending: deque[Any] = deque()
    for seed in itertools.chain(seeds, [None]):
        if seed is not None:
            pending.append(pool.apply_async(_worker, ((config, seed),)))
        while pending and (seed is None or len(pending) >= window):
            yield pending.popleft().get()


def _stderr_note(line: str) -> None:
    sys.stderr.write(f"hsim: note: {line}\n")
    sys.stderr.flush()


def run_episodes(config: RunConfig, progress: bool = True,
                 on_episode: Callable[[dict[str, Any]], None] | None = None,
                 on_note: Callable[[str], None] | None = _stderr_note) -> dict[str, Any]:
    """Run ``config.episodes`` episodes; summary.json is rewritten after each one.

    The run holds its folder for its whole life (:func:`hsim.loop.folder.claim_run_folder`: a lock, the
    refusal of another run's files, ``resume``). Workers are clamped to min(workers, episodes, CPUs),
    with a line to ``on_note`` saying so. Seeds are made one at a time, so the number of episodes is
    unbounded.

    An interrupt (Ctrl-C, SIGTERM) stops the run: finished episodes stay in
    summary.json (marked ``interrupted``) and their MCAP files are complete;
    the episode in progress closes its MCAP file as interrupted.
    """
    from tqdm import tqdm

    workers, note = config.worker_count()
    if note and on_note:
        on_note(note)
    if workers != config.workers:
        config = dataclasses.replace(config, workers=workers)
    with claim_run_folder(config) as folder:
        scene = config.load_scene()  # fail fast on a bad scene, variant or checkpoint, before any worker starts
        policy = load_policy(config.perception, config.checkpoint, scene.task,
                             num_threads=max(1, available_cpus() // config.workers), rigid_pairs=config.rigid_pairs)
        entries: list[dict[str, Any]] = list(folder.kept)
        if folder.kept and on_note:
            on_note(f"resuming {config.out_dir}: {len(folder.kept)} of {config.episodes} episodes already finished")
        seeds = seed_stream(config, skip=folder.done_seeds)
        previous = signal.getsignal(signal.SIGTERM)
        previous_int = signal.getsignal(signal.SIGINT)
        signal.signal(signal.SIGTERM, _sigterm_to_interrupt)
        # Ctrl-C must stop a run even when the parent process left SIGINT ignored
        signal.signal(signal.SIGINT, signal.default_int_handler)
        bar = tqdm(total=config.episodes, initial=len(entries), desc=f"{config.perception} episodes", unit="ep",
                   disable=not progress, leave=False)
        resources = Resources(config, scene, policy) if config.workers == 1 else None
        try:
            if resources is not None:
                results = (run_episode(config, seed, resources) for seed in seeds)
                pool = None
            else:
                pool = mp.get_context("spawn").Pool(config.workers, initializer=_worker_init)
                results = _pooled(pool, config, seeds, window=2 * config.workers)
            try:
                for entry in results:
                    entries.append(entry)
                    _write_summary(config, entries, interrupted=False)
                    bar.update(1)
                    if on_episode:
                        bar.clear()
                        on_episode(entry)
            finally:
                if pool is not None:
                    pool.terminate()
        except KeyboardInterrupt:
            bar.close()
            summary = _write_summary(config, entries, interrupted=True)
            raise RunInterrupted(summary) from None
        finally:
            bar.close()
            if resources is not None:
                resources.close()
            signal.signal(signal.SIGTERM, previous)
            signal.signal(signal.SIGINT, previous_int)
        return _write_summary(config, entries, interrupted=False)


class RunInterrupted(KeyboardInterrupt):
    """A run stopped by Ctrl-C or SIGTERM; ``summary`` holds the finished episodes."""

    def __init__(self, summary: dict[str, Any]) -> None:
        super().__init__("interrupted")
        self.summary = summary
