"""``hsim collect``: oracle demonstrations, logged as MCAP, ready for self-labelling.

A demonstration is an oracle episode (the same loop, primitives and log
format as ``hsim run``) whose camera stream runs at ``frame_rate_hz`` through
the whole episode, arm motion and occlusion included, with a ``/hsim/label``
message beside every streamed frame. :mod:`hsim.demos.labelling` turns the files
into a training set without hand work.

Seeds: demonstrations use seeds below 10000 by default; evaluation
(``hsim run``) starts at 10000, so the two never overlap.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

from hsim.errors import InvalidConfig
from hsim.loop import RunConfig, run_episodes
from hsim.loop.ray_cluster import RayConfig

EVAL_SEED_START = 10000
DEFAULT_DEMOS_DIR = Path("runs/demos")


@dataclass(frozen=True)
class CollectConfig:
    """A set of demonstrations to record.

    Attributes:
        scene: scene MJCF file, e.g. scenes/nut_assembly.xml.
        episodes: number of demonstrations.
        seed: first seed; seed + episodes must stay at or below 10000, where the evaluation seeds begin.
        out_dir: output folder of the MCAP files and summary.json (default runs/demos, which every collection
            overwrites; a folder given here that holds another run's episodes is refused unless --resume or
            --overwrite; a folder another live run is writing to is always refused).
        frame_rate_hz: camera frames per simulated second, each with its /hsim/label message.
        workers: parallel worker processes (default: one per CPU, at most one per demonstration).
        randomize: draw the task's scene randomisation at every reset (the wider layout and the appearance;
            hsim train draws more appearances when it re-renders the frames).
        resume: finish the collection recorded in --out (its missing or interrupted seeds only).
        overwrite: replace the episodes and summary.json another run left in --out.
        ray: record them on Ray actors (``--ray [ADDRESS]``, :mod:`hsim.loop.ray_pool`).
    """

    scene: Path = field(metadata={"positional": True})
    episodes: int = 50
    seed: int = 0
    out_dir: Path | None = field(default=None, metadata={"flag": "--out"})
    frame_rate_hz: float = field(default=5.0, metadata={"flag": "--frame-rate"})
    workers: int | None = None
    randomize: bool = True
    resume: bool = False
    overwrite: bool = False
    ray: RayConfig | None = None

    def __post_init__(self) -> None:
        if self.out_dir is None:  # the default folder: every collection overwrites it (unless resuming it)
            object.__setattr__(self, "out_dir", DEFAULT_DEMOS_DIR)
            object.__setattr__(self, "overwrite", self.overwrite or not self.resume)
        object.__setattr__(self, "out_dir", Path(self.out_dir))
        if self.seed < 0 or self.episodes < 1:
            raise InvalidConfig(f"need seed >= 0 and episodes >= 1, got seed {self.seed}, episodes {self.episodes}")
        if self.seed + self.episodes > EVAL_SEED_START:
            raise InvalidConfig(
                f"demonstration seeds {self.seed}..{self.seed + self.episodes - 1} reach the evaluation seeds "
                f"(>= {EVAL_SEED_START}); pick a --seed so that seed + episodes <= {EVAL_SEED_START}"
            )

    def run_config(self) -> RunConfig:
        """The oracle run that records these demonstrations."""
        import os

        workers = self.workers or max(1, min(os.cpu_count() or 1, self.episodes))
        return RunConfig(scene=self.scene, perception="oracle", episodes=self.episodes, seed=self.seed,
                         out_dir=self.out_dir, workers=workers, log=True, demo_frame_rate_hz=self.frame_rate_hz,
                         randomize=self.randomize, resume=self.resume, overwrite=self.overwrite,
                         ray=self.ray)


def collect_demos(config: CollectConfig, progress: bool = True,
                  on_episode: Callable[[dict[str, Any]], None] | None = None) -> dict[str, Any]:
    """Record the demonstrations; returns the run summary."""
    return run_episodes(config.run_config(), progress=progress, on_episode=on_episode)
