"""``hsim export DEMOS_DIR --lerobot OUT``: demonstrations as a LeRobot v3.0 dataset (flags from
:class:`hsim.export.lerobot.LeRobotExportRequest`)."""

from __future__ import annotations

import argparse
import json
import sys

from hsim.cli.args import add_config_arguments, add_json_flag, config_from_args
from hsim.export.lerobot import LeRobotExportRequest

HELP = "export a folder of demonstrations as a LeRobot v3.0 dataset"


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "export", help=HELP,
        description="Write every episode of a `hsim collect` folder as one LeRobot v3.0 dataset (what "
        "lerobot 0.4's LeRobotDataset loads): the perception camera's frames as an H.264 video, depth in "
        "metres in the parquet, the robot's joint positions, finger opening and grip pose, an action (the next "
        "frame's joint positions and grip pose, this frame's gripper command), the keypoints' pixels, each "
        "frame's sub-task (subtask_index) and each episode's success and calibration. Needs the extra: "
        'pip install -e ".[lerobot]". OUT must not exist; a stopped export leaves none.',
    )
    add_config_arguments(p, LeRobotExportRequest)
    add_json_flag(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from hsim.export.lerobot import export_lerobot

    request = config_from_args(LeRobotExportRequest, args, progress=not args.json)
    info = export_lerobot(request)
    if args.json:
        sys.stdout.write(json.dumps(info, indent=2) + "\n")
    else:
        print(f"export: {info['episodes']} episodes, {info['frames']} frames at {info['fps']} fps in {info['out']}")
    return 0
