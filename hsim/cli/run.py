"""``hsim run``: closed-loop episodes of a scene (flags from :class:`hsim.loop.RunConfig`)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from hsim.cli.args import add_config_arguments, add_json_flag, config_from_args
from hsim.loop.config import RunConfig
from hsim.cli.args import add_ray_arguments, ray_config_from_args

HELP = "run closed-loop episodes and report task success"


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "run", help=HELP,
        description="Run closed-loop episodes: render the perception camera, decide the next sub-task and its "
        "keypoints (SEA Net, the oracle or the Transporter baseline), back-project them with the depth image, pick "
        "or place with mink IK + ruckig trajectories, repeat until done or out of time. Episode i uses seed SEED+i. "
        "Writes OUT/summary.json and OUT/episode_<seed>.mcap. The run locks OUT for its life (a second run into it "
        "is refused); without --out it writes runs/latest, which every run overwrites; an --out that holds another "
        "run's episodes is refused unless --overwrite or --resume (finish that run's missing seeds). A full disk "
        "stops the run in one line (exit 2), summary.json listing the finished episodes; --resume goes on once "
        "there is space.",
    )
    add_config_arguments(p, RunConfig)
    add_ray_arguments(p)
    add_json_flag(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from hsim.errors import DiskFull
    from hsim.loop import format_episode_line, run_episodes
    from hsim.loop.stopped import stopped_by_disk_full
    from hsim.outputs import is_disk_full

    config = config_from_args(RunConfig, args, ray=ray_config_from_args(args))
    try:
        summary = run_episodes(config, progress=not args.json,
                               on_episode=None if args.json else (lambda ep: print(format_episode_line(ep),
                                                                                   flush=True)))
    except (DiskFull, OSError) as exc:  # a full disk: summary.json says what finished, one line how to go on
        if not is_disk_full(exc):
            raise
        raise stopped_by_disk_full(config, exc) from None
    if args.json:
        sys.stdout.write(json.dumps(summary, indent=2) + "\n")
    else:
        print(f"{summary['successes']}/{summary['episodes']} succeeded "
              f"({100 * summary['success_rate']:.1f}%) with {summary['perception']} perception; "
              f"summary in {Path(summary['out_dir']) / 'summary.json'}")
    return 0
