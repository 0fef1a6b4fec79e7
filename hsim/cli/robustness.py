"""``hsim robustness``: a checkpoint over named scene changes, the oracle beside it (flags from
:class:`hsim.tools.robustness.RobustnessRequest`)."""

from __future__ import annotations

import argparse
import json
import sys

from hsim.cli.args import add_config_arguments, add_json_flag, config_from_args
from hsim.cli.args import add_ray_arguments, ray_config_from_args
from hsim.tools.robustness import RobustnessRequest

HELP = "run a checkpoint, not retrained, over named scene changes (light, surfaces, camera, clutter, layout)"


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "robustness", help=HELP,
        description="For every variant of a variants file (default: the project's own, scenes/<task>.variants.json; "
        "the format is docs/randomization.md) run the checkpoint and the oracle on the same seeds and print a table "
        "with 95% Wilson intervals; writes OUT/robustness.json, .md and .png. A variant that moves the camera "
        "gets a copy of the scene with the camera moved, calibrated with hsim calibrate and run with its "
        "calibration file.",
    )
    add_config_arguments(p, RobustnessRequest)
    add_ray_arguments(p)
    add_json_flag(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from hsim.tools.robustness import format_table, run_robustness

    req = config_from_args(RobustnessRequest, args, ray=ray_config_from_args(args))
    result = run_robustness(req, progress=not args.json, on_line=None if args.json else (lambda s: print(s, flush=True)))
    if args.json:
        sys.stdout.write(json.dumps(result, indent=2) + "\n")
    else:
        print(format_table(result))
        print(f"table and plot in {req.out_dir}")
    return 0
