"""``hsim calibrate``: calibrate the perception camera (flags from :class:`hsim.tools.calibrate.CalibrateRequest`
and :class:`hsim.tools.calibrate.CalibrationConfig`)."""

from __future__ import annotations

import argparse
import json
import sys

from hsim.tools.calibrate import CalibrateRequest, CalibrationConfig
from hsim.cli.args import add_config_arguments, add_json_flag, config_from_args

HELP = "calibrate the perception camera from rendered checkerboard images (OpenCV)"


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "calibrate", help=HELP,
        description="Estimate the perception camera as one would a real one: a checkerboard held by the gripper is "
        "rendered at many poses; cv2.calibrateCamera gives the intrinsics, cv2.calibrateHandEye the camera pose in "
        "the robot base frame. Writes an OpenCV FileStorage YAML file and reports the RMS reprojection error and "
        "the deviation from the scene's own camera.",
    )
    add_config_arguments(p, CalibrateRequest)
    add_config_arguments(p, CalibrationConfig)
    add_json_flag(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from hsim.tools.calibrate import calibrate_scene, format_report

    req = config_from_args(CalibrateRequest, args)
    config = config_from_args(CalibrationConfig, args)
    report = calibrate_scene(req.scene, out_path=req.out, config=config, progress=not args.json)
    if args.json:
        sys.stdout.write(json.dumps(report, indent=2, default=str) + "\n")
    else:
        print(format_report(report))
    return 0
