"""``hsim collect``: record oracle demonstrations for training."""

from __future__ import annotations

import argparse
from pathlib import Path


def _handler(args: argparse.Namespace) -> int:
    import json
    import sys

    from hsim.collect import collect_demos
    from hsim.runner import format_episode_line

    summary = collect_demos(args.scene, args.episodes, args.seed, args.out, frame_rate_hz=args.frame_rate,
                            workers=args.workers, progress=not args.json,
                            on_episode=None if args.json else (lambda e: print(format_episode_line(e), flush=True)))
    if args.json:
        sys.stdout.write(json.dumps(summary, indent=2) + "\n")
    else:
        print(f"{summary['successes']}/{summary['episodes']} demonstrations succeeded; MCAP files in {args.out}")
    return 0


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "collect",
        help="record oracle demonstrations (MCAP) for training SEA Net",
        description="Run the oracle controller and log each episode as MCAP (the format of hsim run) with the "
        "perception camera streamed at --frame-rate through the whole episode and a /hsim/label message per "
        "frame (keypoint world poses, visibility, gripper command). `hsim train` labels them itself.",
    )
    p.add_argument("scene", type=Path)
    p.add_argument("--episodes", type=int, default=50, help="number of demonstrations (default 50)")
    p.add_argument("--seed", type=int, default=0, help="first seed (default 0; must stay below 10000, the evaluation seeds)")
    p.add_argument("--out", type=Path, default=Path("runs/demos"), help="output folder (default runs/demos)")
    p.add_argument("--frame-rate", type=float, default=5.0, help="camera frames per simulated second (default 5)")
    p.add_argument("--workers", type=int, default=1, help="parallel processes")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    p.set_defaults(func=_handler)
