"""``hsim train``: SEA Net (or the Transporter baseline) from demonstrations (flags from
:class:`hsim.demos.train.TrainRequest` and :class:`perception.learning.task_training.TaskTrainConfig`)."""

from __future__ import annotations

import argparse
import json
import sys

from hsim.cli.args import add_config_arguments, add_json_flag, config_from_args
from hsim.demos.train import TrainRequest
from perception.learning.task_train_config import TaskTrainConfig

HELP = "train SEA Net (or the Transporter baseline) on self-labelled demonstrations"


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "train", help=HELP,
        description="Label the demonstrations in --demos from their logs alone (keypoint pixels by projecting the "
        "logged keypoint poses through the logged calibration; classes by segmenting the fingers' measured opening "
        "with the thesis's Algorithms 1 and 2), re-render every frame under drawn scene appearances (the resting "
        "nuts turned too), hold out the last 20% of demonstrations for validation (from 20 demonstrations on), "
        "train SEA Net (its class head also reads the robot's finger opening) and write a checkpoint that records "
        "what it was made for. Every --eval-every steps the training's state is kept beside --out (its suffix "
        "replaced by .train-state.pt); after a stop, the same command with --resume goes on from it to the same end. "
        "--model transporter trains the data-efficiency study's baseline on the same frames "
        "instead: the Transporter pick net with role channels and no class head.",
    )
    add_config_arguments(p, TrainRequest)
    add_config_arguments(p, TaskTrainConfig)
    add_json_flag(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from hsim.demos.train import TrainInterrupted, format_train_report, train_from_demos
    from hsim.errors import InvalidConfig

    request = config_from_args(TrainRequest, args)
    try:
        config = config_from_args(TaskTrainConfig, args, progress=not args.json)
    except ValueError as exc:
        raise InvalidConfig(str(exc)) from None
    from hsim.signals import restore_handlers, stop_on_signals

    previous = stop_on_signals()  # SIGTERM stops a training as Ctrl-C does: its state kept, one line saying so
    try:
        report = train_from_demos(request, config, progress=not args.json)
    except TrainInterrupted as exc:
        reason = getattr(exc.__cause__ or exc.__context__, "reason", None)
        sys.stderr.write(f"hsim train: {exc}" + (f" ({reason})" if reason else "") + "\n")
        return 130
    finally:
        restore_handlers(previous)
    if args.json:
        sys.stdout.write(json.dumps(report, indent=2, default=float) + "\n")
    else:
        print(format_train_report(report))
    return 0
