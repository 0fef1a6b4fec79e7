"""``hsim train``: train SEA Net on demonstrations recorded by ``hsim collect``."""

from __future__ import annotations

import argparse
from pathlib import Path


def _handler(args: argparse.Namespace) -> int:
    import json
    import sys

    from hsim.train import format_train_report, train_from_demos
    from perception.task_training import TaskTrainConfig

    config = TaskTrainConfig(class_weight=args.class_weight, width=args.width, epochs=args.epochs,
                             patience=args.patience, batch_size=args.batch_size, lr=args.lr,
                             head_attend=not args.no_head_attend, seed=args.seed, num_threads=args.threads,
                             progress=not args.json)
    report = train_from_demos(args.scene, args.demos, args.out, config, max_demos=args.max_demos,
                              frame_stride=args.frame_stride, progress=not args.json)
    if args.json:
        sys.stdout.write(json.dumps(report, indent=2, default=float) + "\n")
    else:
        print(format_train_report(report))
    return 0


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "train",
        help="train SEA Net on self-labelled demonstrations",
        description="Label the demonstrations in --demos from their logs alone (keypoint pixels by projecting the "
        "logged keypoint poses through the logged calibration; classes by segmenting the gripper command with the "
        "thesis's Algorithms 1 and 2), hold out the last 20%% of demonstrations for validation, train SEA Net with "
        "early stopping and write a checkpoint that records what it was made for.",
    )
    p.add_argument("scene", type=Path)
    p.add_argument("--demos", type=Path, default=Path("runs/demos"), help="folder written by hsim collect")
    p.add_argument("--out", type=Path, default=Path("runs/seanet.pt"), help="checkpoint to write")
    p.add_argument("--max-demos", type=int, default=None, help="use only the first N successful demonstrations")
    p.add_argument("--frame-stride", type=int, default=2,
                   help="train on every n-th frame of each demonstration (default 2; validation uses all)")
    p.add_argument("--width", type=float, default=0.25, help="hourglass width multiplier (default 0.25)")
    p.add_argument("--epochs", type=int, default=6)
    p.add_argument("--patience", type=int, default=3, help="early stopping patience in epochs")
    p.add_argument("--batch-size", type=int, default=16)
    p.add_argument("--lr", type=float, default=1e-3)
    p.add_argument("--class-weight", type=float, default=10.0, help="lambda of eq. 5.3 (thesis: 1; default 10)")
    p.add_argument("--no-head-attend", action="store_true",
                   help="class head on the pooled bottleneck only, as in the thesis (default: it also reads the "
                   "decoder features under each keypoint's heatmap)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=None, help="torch threads (default: torch's choice)")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=_handler)
