"""``hsim scene``: describe a scene (flags from :class:`hsim.tools.scene_info.SceneRequest`)."""

from __future__ import annotations

import argparse
import json
import sys

from hsim.cli.args import add_config_arguments, add_json_flag, config_from_args
from hsim.tools.scene_info import SceneRequest

HELP = "describe a scene: bodies, cameras, the task's sub-tasks and keypoints"


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "scene", help=HELP,
        description="Print a scene's bodies, cameras (resolution, intrinsics K, mm per pixel at the keypoints), the "
        "task's sub-tasks and keypoints. With --render, write the perception camera's frame with every "
        "keypoint's projection drawn on it.",
    )
    add_config_arguments(p, SceneRequest)
    add_json_flag(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from hsim.tools.scene_info import describe_scene, format_scene, render_keypoints

    req = config_from_args(SceneRequest, args)
    rendered = None if req.render is None else render_keypoints(req.scene, req.render, seed=req.seed,
                                                                calibration=req.calibration)
    info = describe_scene(req.scene, seed=req.seed, calibration=req.calibration)
    if rendered is not None:
        info["render"] = str(rendered)
    if args.json:
        sys.stdout.write(json.dumps(info, indent=2, default=str) + "\n")
    else:
        print(format_scene(info))
    return 0
