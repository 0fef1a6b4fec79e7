"""``hsim run``: closed-loop episodes of a scene."""

from __future__ import annotations

import argparse
from pathlib import Path


def _handler(args: argparse.Namespace) -> int:
    import json
    import sys

    from hsim.runner import RunConfig, format_episode_line, run_episodes

    config = RunConfig(
        scene=args.scene,
        perception=args.perception,
        episodes=args.episodes,
        seed=args.seed,
        out_dir=args.out,
        workers=args.workers,
        checkpoint=args.checkpoint,
        calibration=args.calibration,
        log=not args.no_log,
        gate_by_grasp=not args.no_gate,
        follow_task_order=args.task_order,
        image_rate_hz=args.image_rate,
        stream_antialias=args.exact_stream,
        log_process=False if args.log_inline else None,
    )
    summary = run_episodes(config, progress=not args.json,
                           on_episode=None if args.json else (lambda ep: print(format_episode_line(ep), flush=True)))
    if args.json:
        sys.stdout.write(json.dumps(summary, indent=2) + "\n")
    else:
        print(f"{summary['successes']}/{summary['episodes']} succeeded "
              f"({100 * summary['success_rate']:.1f}%) with {summary['perception']} perception; "
              f"summary in {Path(summary['out_dir']) / 'summary.json'}")
    return 0


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "run",
        help="run closed-loop episodes and report task success",
        description="Run closed-loop episodes: render the perception camera, decide the next sub-task and "
        "its keypoints (SEA Net, the oracle or the Transporter baseline), back-project them with the depth image, pick or place with "
        "mink IK + ruckig trajectories, repeat until done or out of time. Episode i uses seed SEED+i. Writes "
        "OUT/summary.json and OUT/episode_<seed>.mcap.",
    )
    p.add_argument("scene", type=Path, help="scene MJCF file, e.g. scenes/nut_assembly.xml")
    p.add_argument("--perception", choices=("seanet", "oracle", "transporter"), default="seanet",
                   help="seanet: the learned policy (default); oracle: ground-truth keypoints through the same camera; "
                        "transporter: the headless Transporter pick net baseline, which follows the task's order "
                        "(needs --checkpoint from `hsim train --model transporter`)")
    p.add_argument("--episodes", type=int, default=10, help="number of episodes (default 10)")
    p.add_argument("--seed", type=int, default=10000,
                   help="first seed (default 10000: evaluation seeds never overlap the training seeds below 10000)")
    p.add_argument("--out", type=Path, default=Path("runs/latest"), help="output folder (default runs/latest)")
    p.add_argument("--workers", type=int, default=1, help="parallel worker processes (results equal a serial run)")
    p.add_argument("--checkpoint", type=Path, default=None, help="SEA Net or Transporter checkpoint (default: the SEA Net one shipped beside the scene)")
    p.add_argument("--calibration", type=Path, default=None, help="camera calibration file (default: the scene's own camera)")
    p.add_argument("--no-log", action="store_true", help="do not write MCAP files")
    p.add_argument("--image-rate", type=float, default=2.0,
                   help="camera frames per simulated second in the log, besides every decision frame (default 2)")
    p.add_argument("--exact-stream", action="store_true",
                   help="render the logged camera stream exactly like the perception frames (default: without "
                        "multisampling, about half the cost in software GL; decision frames are always exact)")
    p.add_argument("--log-inline", action="store_true",
                   help="write the log in the episode's own process (default with one worker: a writer process "
                        "renders and writes it while the physics goes on)")
    p.add_argument("--no-gate", action="store_true",
                   help="act on the network's class alone, without ruling out sub-tasks the robot's own grasp state excludes")
    p.add_argument("--task-order", action="store_true",
                   help="take the sub-task from the task's fixed order and the robot's own grasp record instead of "
                        "SEA Net's class head (an ablation; the transporter baseline always does this)")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    p.set_defaults(func=_handler)
