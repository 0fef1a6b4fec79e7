"""``hsim train``: train SEA Net (or the Transporter baseline) on demonstrations recorded by ``hsim collect``."""

from __future__ import annotations

import argparse
from pathlib import Path


def _handler(args: argparse.Namespace) -> int:
    import json
    import sys

    from hsim.train import format_train_report, train_from_demos
    from perception.task_training import TaskTrainConfig

    from hsim.errors import HsimError

    try:
        config = TaskTrainConfig(class_weight=args.class_weight, width=args.width, epochs=args.epochs,
                                 patience=args.patience, batch_size=args.batch_size, lr=args.lr,
                                 head_attend=not args.no_head_attend, model=args.model, seed=args.seed,
                                 num_threads=args.threads, progress=not args.json)
    except ValueError as exc:
        raise HsimError(str(exc)) from None
    out = args.out if args.out is not None else Path(f"runs/{args.model.replace('_', '')}.pt")
    report = train_from_demos(args.scene, args.demos, out, config, max_demos=args.max_demos,
                              frame_stride=args.frame_stride, progress=not args.json)
    if args.json:
        sys.stdout.write(json.dumps(report, indent=2, default=float) + "\n")
    else:
        print(format_train_report(report))
    return 0


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "train",
        help="train SEA Net (or the Transporter baseline) on self-labelled demonstrations",
        description="Label the demonstrations in --demos from their logs alone (keypoint pixels by projecting the "
        "logged keypoint poses through the logged calibration; classes by segmenting the gripper command with the "
        "thesis's Algorithms 1 and 2), hold out the last 20%% of demonstrations for validation, train SEA Net with "
        "early stopping and write a checkpoint that records what it was made for. --model transporter trains "
        "the data-efficiency study's baseline on the same frames instead: the Transporter pick net with two role "
        "channels (the point to act on; for a pick, the nut centre) and no class head.",
    )
    p.add_argument("scene", type=Path)
    p.add_argument("--demos", type=Path, default=Path("runs/demos"), help="folder written by hsim collect")
    p.add_argument("--out", type=Path, default=None, help="checkpoint to write (default runs/seanet.pt, or "
                   "runs/transporter.pt with --model transporter)")
    p.add_argument("--model", choices=("sea_net", "transporter"), default="sea_net",
                   help="sea_net (default), or transporter: the headless baseline run with `hsim run --perception "
                   "transporter`")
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
