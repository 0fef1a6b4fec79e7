"""What the 3D scene topic (/hsim/scene, foxglove.SceneUpdate) adds to an episode log.

Runs one oracle episode (default seed 10000) twice, logging in-process: as hsim logs it, and with
``EpisodeLogger.log_scene`` turned into a no-op; prints both file sizes, the topic's own bytes and the
overhead. The episode's outcome and simulated time must be the same both times (logging never steers).

    python benchmarks/scene_overhead.py [--seed 10000]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
SCENE = REPO / "scenes" / "nut_assembly.xml"


def run_once(out: Path, seed: int, with_scene: bool) -> dict:
    from hsim.log.writer import EpisodeLogger
    from hsim.loop import RunConfig, run_episodes

    original = EpisodeLogger.log_scene
    if not with_scene:
        EpisodeLogger.log_scene = lambda self, t_s, drawings: None  # type: ignore[method-assign]
    try:
        summary = run_episodes(RunConfig(scene=SCENE, perception="oracle", episodes=1, seed=seed, out_dir=out,
                                         log_process=False), progress=False)
    finally:
        EpisodeLogger.log_scene = original  # type: ignore[method-assign]
    return summary["episodes_list"][0]


def scene_topic_bytes(path: Path) -> tuple[int, int]:
    """(messages, payload bytes) on /hsim/scene."""
    from mcap.reader import make_reader

    n = size = 0
    with open(path, "rb") as f:
        for _, _, message in make_reader(f).iter_messages(topics=["/hsim/scene"]):
            n += 1
            size += len(message.data)
    return n, size


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seed", type=int, default=10000)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        with_scene = run_once(Path(tmp) / "with", args.seed, True)
        without = run_once(Path(tmp) / "without", args.seed, False)
        size_with = Path(with_scene["mcap"]).stat().st_size
        size_without = Path(without["mcap"]).stat().st_size
        n, payload = scene_topic_bytes(Path(with_scene["mcap"]))
    same = (with_scene["success"], with_scene["sim_s"]) == (without["success"], without["sim_s"])
    print(f"oracle episode, seed {args.seed}: success {with_scene['success']}, sim {with_scene['sim_s']} s "
          f"(identical without the topic: {same})")
    print(f"with /hsim/scene:    {size_with:>9} bytes")
    print(f"without /hsim/scene: {size_without:>9} bytes")
    print(f"/hsim/scene: {n} messages, {payload} payload bytes (uncompressed)")
    print(f"overhead: {size_with - size_without} bytes = {100 * (size_with - size_without) / size_without:.2f}% "
          f"(bar: under 10%)")
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
