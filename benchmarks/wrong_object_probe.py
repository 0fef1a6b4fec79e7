"""The wrong-object probe: the first pick of the square nut is given the round nut's keypoints.

The fingers close on the round nut while the robot's record says square nut.
For each seeded episode this prints whether the look after the lift saw it
(``wrong_object`` counted), how far the round nut landed from where it stood
when it was put back (ground truth, read here to judge only), and whether the
episode then succeeded.

    python benchmarks/wrong_object_probe.py                       # oracle, seeds 20000-20009
    python benchmarks/wrong_object_probe.py --perception seanet --seeds 10 --start 20000
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
SCENE = REPO / "scenes" / "nut_assembly.xml"  # the probe swaps its two nuts


def probe_episode(resources, config, seed: int, meant: str, other: str) -> dict:
    """One probed episode: {seed, seen, put_back_m, success, failure}."""
    from hsim.loop.episode import Episode, EpisodeCutShort
    from hsim.policies.probe import WrongObjectProbe

    ep = Episode(config, resources, seed)
    other_id = ep.scene.body_id(ep.task.object(other).body)
    before = ep.data.xpos[other_id].copy()
    landed: list[np.ndarray] = []
    put_back = ep.primitives.put_back

    def spy(*args, **kwargs):
        res = put_back(*args, **kwargs)
        landed.append(ep.data.xpos[other_id].copy())
        return res

    ep.primitives.put_back = spy
    try:
        probe = WrongObjectProbe(resources.policy.for_episode(ep), ep.task, meant, other)
        try:
            failure = ep.run(probe)
        except EpisodeCutShort as exc:
            failure = None if ep.judge() else exc
    finally:
        del ep.primitives.put_back
    moved = None if not landed else float(np.linalg.norm(landed[0][:2] - before[:2]))
    return {"seed": seed, "swapped": probe.swapped_at_s is not None, "seen": ep.stats.wrong_object > 0,
            "recoveries": ep.stats.wrong_object,
            "put_back_m": moved, "success": failure is None, "failure": None if failure is None else str(failure)}


def main() -> int:
    os.environ.setdefault("MUJOCO_GL", "egl")
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--perception", default="oracle", help="oracle (default) or seanet")
    ap.add_argument("--start", type=int, default=20000, help="first seed (default 20000)")
    ap.add_argument("--seeds", type=int, default=10, help="how many seeds (default 10)")
    args = ap.parse_args()

    from hsim.errors import HsimError
    from hsim.loop import RunConfig
    from hsim.loop.episode import Resources

    with tempfile.TemporaryDirectory() as out:
        try:
            config = RunConfig(scene=SCENE, perception=args.perception, episodes=args.seeds, seed=args.start,
                               out_dir=Path(out), log=False, workers=1)
            resources = Resources(config)
        except HsimError as exc:
            print(f"wrong_object_probe: {exc}", file=sys.stderr)
            return 2
        rows = []
        with resources:
            for seed in range(args.start, args.start + args.seeds):
                row = probe_episode(resources, config, seed, "SquareNut", "RoundNut")
                rows.append(row)
                put = "-" if row["put_back_m"] is None else f"{row['put_back_m'] * 100:.1f} cm"
                print(f"seed {seed}: swapped {row['swapped']}, seen {row['seen']}, put back {put}, "
                      f"success {row['success']}" + ("" if row["success"] else f" ({row['failure']})"), flush=True)
    ok = sum(r["seen"] and r["put_back_m"] is not None and r["put_back_m"] < 0.02 and r["success"] for r in rows)
    print(f"{args.perception}: {ok}/{len(rows)} probed episodes seen, put back within 2 cm and then solved "
          f"(seen {sum(r['seen'] for r in rows)}, solved {sum(r['success'] for r in rows)})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
