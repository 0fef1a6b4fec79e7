"""``hsim collect``: record oracle demonstrations (flags from :class:`hsim.demos.collect.CollectConfig`)."""

from __future__ import annotations

import argparse
import json
import sys

from hsim.cli.args import add_config_arguments, add_json_flag, config_from_args
from hsim.demos.collect import CollectConfig
from hsim.cli.args import add_ray_arguments, ray_config_from_args

HELP = "record oracle demonstrations (MCAP) for training SEA Net"


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "collect", help=HELP,
        description="Run the oracle controller and log each episode as MCAP (the format of hsim run) with the "
        "perception camera streamed at --frame-rate through the whole episode and a /hsim/label message per "
        "frame (keypoint world poses, visibility, gripper command). `hsim train` labels them itself.",
    )
    add_config_arguments(p, CollectConfig)
    add_ray_arguments(p)
    add_json_flag(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from hsim.demos.collect import collect_demos
    from hsim.errors import DiskFull
    from hsim.loop import format_episode_line
    from hsim.loop.stopped import stopped_by_disk_full
    from hsim.outputs import is_disk_full

    config = config_from_args(CollectConfig, args, ray=ray_config_from_args(args))
    try:
        summary = collect_demos(config, progress=not args.json,
                                on_episode=None if args.json else (lambda e: print(format_episode_line(e),
                                                                                   flush=True)))
    except (DiskFull, OSError) as exc:
        if not is_disk_full(exc):
            raise
        raise stopped_by_disk_full(config.run_config(), exc) from None
    if args.json:
        sys.stdout.write(json.dumps(summary, indent=2) + "\n")
    else:
        print(f"{summary['successes']}/{summary['episodes']} demonstrations succeeded; MCAP files in {config.out_dir}")
    return 0
