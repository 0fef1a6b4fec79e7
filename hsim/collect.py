"""``hsim collect``: oracle demonstrations, logged as MCAP, ready for self-labelling.

A demonstration is an oracle episode (the same loop, primitives and log
format as ``hsim run``) whose camera stream runs at ``frame_rate_hz`` through
the whole episode, arm motion and occlusion included, with a ``/hsim/label``
message beside every streamed frame. :mod:`hsim.labelling` turns the files
into a training set without hand work.

Seeds: demonstrations use seeds below 10000 by default; evaluation
(``hsim run``) starts at 10000, so the two never overlap.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Callable

from hsim.errors import InvalidConfig
from hsim.runner import RunConfig, run_episodes

EVAL_SEED_START = 10000


def collect_demos(scene: Path, episodes: int, seed: int, out_dir: Path, frame_rate_hz: float = 5.0,
                  workers: int = 1, progress: bool = True,
                  on_episode: Callable[[dict[str, Any]], None] | None = None) -> dict[str, Any]:
    """Record ``episodes`` oracle demonstrations with seeds ``seed ..``; returns the run summary."""
    if seed + episodes > EVAL_SEED_START:
        raise InvalidConfig(
            f"demonstration seeds {seed}..{seed + episodes - 1} reach the evaluation seeds (>= {EVAL_SEED_START}); "
            f"pick a --seed so that seed + episodes <= {EVAL_SEED_START}"
        )
    config = RunConfig(scene=scene, perception="oracle", episodes=episodes, seed=seed, out_dir=out_dir,
                       workers=workers, log=True, demo_frame_rate_hz=frame_rate_hz)
    return run_episodes(config, progress=progress, on_episode=on_episode)
