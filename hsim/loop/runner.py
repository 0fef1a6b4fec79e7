"""Runs of many episodes: serially or on worker processes; summary.json after each.

:func:`run_episodes` runs ``config.episodes`` seeded episodes
(:func:`hsim.loop.episode.run_episode`; with workers, on a
:class:`hsim.loop.workers.WorkerPool`), streams each finished entry to a
callback, rewrites ``summary.json`` after every episode, and on Ctrl-C or
SIGTERM keeps the finished episodes (:class:`RunInterrupted`).
"""

from __future__ import annotations

import dataclasses
import json
import signal
import sys
from collections.abc import Callable, Collection, Iterator
from typing import Any

import numpy as np

from hsim.outputs import SUMMARY_FILE
from hsim.errors import SignalInterrupt
from hsim.failures import count_by_kind
from hsim.loop.config import RunConfig
from hsim.loop.episode import Resources, run_episode
from hsim.loop.folder import RunFolder, claim_run_folder, recorded_config
from hsim.loop.workers import WorkerPool
from hsim.policies.registry import load_policy
from hsim.signals import restore_handlers, stop_on_signals


def format_episode_line(entry: dict[str, Any]) -> str:
    mark = "ok  " if entry["success"] else "FAIL"
    line = f"seed {entry['seed']:>6}  {mark}  sim {entry['sim_s']:6.2f} s  wall {entry['wall_s']:6.2f} s"
    return line + (f"  {entry['failure']}" if entry["failure"] else "")


def summarize(config: RunConfig, entries: list[dict[str, Any]], interrupted: bool = False,
              interrupted_by: str | None = None) -> dict[str, Any]:
    """summary.json of ``entries`` (sorted by seed); ``interrupted_by``: the stop's signal, e.g. ``"SIGTERM"``."""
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
        "interrupted_by": interrupted_by if interrupted else None,
        "failures_by_kind": count_by_kind([e["failure_kind"] for e in entries]),
        **_wide_reset_figures(entries),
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


def _wide_reset_figures(entries: list[dict[str, Any]]) -> dict[str, Any]:
    """A wide reset's figures (episodes that record a placement): samples rejected and why, success over the
    accepted ones, and the share of placement draws redrawn for an overlap; nothing for other runs."""
    wide = [e for e in entries if "placement" in e]
    if not wide:
        return {}
    accepted = [e for e in wide if e.get("accepted", True)]
    draws = sum(e["placement"]["draws"] for e in wide)
    redrawn = sum(e["placement"]["overlap_rejections"] for e in wide)
    return {"accepted_episodes": len(accepted),
            "rejected": {"unreachable": len(wide) - len(accepted)},
            "rejection_rate_unreachable": (len(wide) - len(accepted)) / len(wide),
            "success_rate_accepted": (sum(int(e["success"]) for e in accepted) / len(accepted)) if accepted else 0.0,
            "placement_draws": draws,
            "overlap_redraw_rate": redrawn / draws if draws else 0.0}


def _write_summary(config: RunConfig, entries: list[dict[str, Any]], interrupted: bool,
                   interrupted_by: str | None = None) -> dict[str, Any]:
    summary = summarize(config, entries, interrupted, interrupted_by)
    path = config.out_dir / SUMMARY_FILE
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(summary, indent=2))
    tmp.replace(path)
    return summary


def seed_stream(config: RunConfig, skip: Collection[int] = ()) -> Iterator[int]:
    """The run's seeds, SEED..SEED+EPISODES-1 without ``skip``, made one at a time (never a list of them all)."""
    return (s for s in range(config.seed, config.seed + config.episodes) if s not in skip)


def _stderr_note(line: str) -> None:
    sys.stderr.write(f"hsim: note: {line}\n")
    sys.stderr.flush()


def _stop_signal(exc: KeyboardInterrupt) -> tuple[int, str]:
    """(the signal to pass on to workers, the reason summary.json records) of an interrupt."""
    if isinstance(exc, SignalInterrupt):
        return exc.signum, exc.reason
    return signal.SIGINT, "SIGINT"  # a bare KeyboardInterrupt: Python's own Ctrl-C handler


def run_episodes(config: RunConfig, progress: bool = True,
                 on_episode: Callable[[dict[str, Any]], None] | None = None,
                 on_note: Callable[[str], None] | None = _stderr_note) -> dict[str, Any]:
    """Run ``config.episodes`` episodes; summary.json is rewritten after each one.

    The run holds its folder for its whole life (:func:`hsim.loop.folder.claim_run_folder`: a lock, the
    refusal of another run's files, ``resume``). Workers are clamped to min(workers, episodes, CPUs),
    with a line to ``on_note`` saying so. Seeds are made one at a time, so the number of episodes is
    unbounded. With several workers the episodes run on a :class:`hsim.loop.workers.WorkerPool`, and with
    ``config.ray`` on a :class:`hsim.loop.ray_pool.RayPool` (Ray actors; the CPUs of a joined cluster
    bound the workers, not this machine's); either way a worker that dies has its episode run again
    once, then recorded as ``worker_died``.

    An interrupt (Ctrl-C, SIGTERM; from the moment the folder is claimed, start-up included) stops the
    run: finished episodes stay in summary.json (marked ``interrupted``, with ``interrupted_by`` the
    signal's name) and their MCAP files are complete; each episode in progress, serial or on a worker,
    closes its MCAP file as interrupted with the signal's name. Raises :class:`RunInterrupted`.
    """
    workers, note = config.worker_count()
    if config.ray is not None and not config.ray.starts_local:  # the cluster's CPUs count, not this machine's
        workers, note = min(config.workers, config.episodes), None
    if note and on_note:
        on_note(note)
    if workers != config.workers:
        config = dataclasses.replace(config, workers=workers)
    # Ctrl-C and SIGTERM raise SignalInterrupt from here on, once (later ones are ignored while the run stops);
    # this also makes Ctrl-C stop a run whose parent process left SIGINT ignored
    previous = stop_on_signals()
    try:
        with claim_run_folder(config) as folder:
            entries: list[dict[str, Any]] = list(folder.kept)
            try:
                _run(config, folder, entries, progress, on_episode, on_note)
            except KeyboardInterrupt as exc:
                summary = _write_summary(config, entries, interrupted=True, interrupted_by=_stop_signal(exc)[1])
                raise RunInterrupted(summary) from None
            return _write_summary(config, entries, interrupted=False)
    finally:
        restore_handlers(previous)


def _run(config: RunConfig, folder: RunFolder, entries: list[dict[str, Any]], progress: bool,
         on_episode: Callable[[dict[str, Any]], None] | None, on_note: Callable[[str], None] | None) -> None:
    """The episodes of a claimed folder, appended to ``entries`` as they finish (an interrupt propagates)."""
    from tqdm import tqdm

    scene = config.load_scene()  # fail fast on a bad scene, variant or checkpoint, before any worker starts
    policy = load_policy(config.perception, config.checkpoint, scene.task, rigid_pairs=config.rigid_pairs,
                         device=config.device if config.ray is None else "cpu")
    if folder.kept and on_note:
        on_note(f"resuming {config.out_dir}: {len(folder.kept)} of {config.episodes} episodes already finished")
    seeds = seed_stream(config, skip=folder.done_seeds)
    bar = tqdm(total=config.episodes, initial=len(entries), desc=f"{config.perception} episodes", unit="ep",
               disable=not progress, leave=False)

    def finished(entry: dict[str, Any]) -> None:
        entries.append(entry)
        _write_summary(config, entries, interrupted=False)
        bar.update(1)
        if on_episode:
            bar.clear()
            on_episode(entry)

    try:
        if config.workers == 1 and config.ray is None:
            with Resources(config, scene, policy) as resources:
                for seed in seeds:
                    finished(run_episode(config, seed, resources))
            return
        pool = _pool(config, on_note)
        try:
            for entry in pool.run(seeds):
                finished(entry)
        except KeyboardInterrupt as exc:
            listed = {e["seed"] for e in entries}
            for entry in pool.stop(_stop_signal(exc)[0]):  # the workers' episodes close as interrupted
                if entry["seed"] not in listed:  # (finished while the others stopped, or not yet taken)
                    entries.append(entry)
            raise
        finally:
            pool.close()
    finally:
        bar.close()


def _pool(config: RunConfig, on_note: Callable[[str], None] | None) -> WorkerPool:
    """The run's workers: local processes, or Ray actors with ``config.ray`` (the same interface)."""
    if config.ray is None:
        return WorkerPool(config, config.workers, on_note=on_note)
    from hsim.loop.ray_pool import RayPool

    return RayPool(config, config.workers, on_note=on_note)  # type: ignore[return-value]


class RunInterrupted(KeyboardInterrupt):
    """A run stopped by Ctrl-C or SIGTERM; ``summary`` holds the finished episodes, ``reason`` the signal's name."""

    def __init__(self, summary: dict[str, Any]) -> None:
        super().__init__("interrupted")
        self.summary = summary
        self.reason: str | None = summary.get("interrupted_by")
