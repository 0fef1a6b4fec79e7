"""The command-line interface: parse arguments, call an importable function.

Each subcommand's handler imports what it needs lazily (so ``hsim --help`` is
fast and ``hsim scene`` does not import torch) and calls one function. Every
:class:`~hsim.errors.HsimError` becomes one line on stderr and exit code 2.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any, Callable

from hsim.errors import HsimError


def _print_json(obj: Any) -> None:
    sys.stdout.write(json.dumps(obj, indent=2, default=str) + "\n")


# --- scene ------------------------------------------------------------------


def _cmd_scene(args: argparse.Namespace) -> int:
    from hsim.scene_info import describe_scene, render_keypoints

    info = describe_scene(args.scene, seed=args.seed, calibration=args.calibration)
    if args.render is not None:
        info["render"] = str(render_keypoints(args.scene, args.render, seed=args.seed, calibration=args.calibration))
    if args.json:
        _print_json(info)
    else:
        from hsim.scene_info import format_scene

        print(format_scene(info))
    return 0


def _add_scene(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "scene",
        help="describe a scene: bodies, cameras, the task's sub-tasks and keypoints",
        description="Print a scene's bodies, cameras (resolution, intrinsics K), the task's "
        "sub-tasks and keypoints. With --render, write the perception camera's frame with every "
        "keypoint's projection drawn on it.",
    )
    p.add_argument("scene", type=Path, help="scene MJCF file, e.g. scenes/nut_assembly.xml")
    p.add_argument("--seed", type=int, default=0, help="placement seed for --render (default 0)")
    p.add_argument("--render", type=Path, default=None, metavar="PNG", help="write the annotated frame here")
    p.add_argument("--calibration", type=Path, default=None, help="camera calibration file (default: the scene's own camera)")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of text")
    p.set_defaults(func=_cmd_scene)


# --- calibrate --------------------------------------------------------------


def _cmd_calibrate(args: argparse.Namespace) -> int:
    from hsim.calibrate import CalibrationConfig, calibrate_scene, format_report

    config = CalibrationConfig(num_poses=args.poses, seed=args.seed)
    report = calibrate_scene(args.scene, out_path=args.out, config=config, progress=not args.json)
    if args.json:
        _print_json(report)
    else:
        print(format_report(report))
    return 0


def _add_calibrate(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "calibrate",
        help="calibrate the perception camera from rendered checkerboard images (OpenCV)",
        description="Estimate the perception camera as one would a real one: a checkerboard held by "
        "the gripper is rendered at many poses; cv2.calibrateCamera gives the intrinsics, "
        "cv2.calibrateHandEye the camera pose in the robot base frame. Writes an OpenCV "
        "FileStorage YAML file and reports the RMS reprojection error and the deviation from the "
        "scene's own camera.",
    )
    p.add_argument("scene", type=Path)
    p.add_argument("--out", type=Path, default=Path("runs/calibration.yaml"), help="calibration file to write (default runs/calibration.yaml)")
    p.add_argument("--poses", type=int, default=25, help="number of board poses (default 25)")
    p.add_argument("--seed", type=int, default=0, help="seed of the board poses (default 0)")
    p.add_argument("--json", action="store_true", help="print one JSON object with the figures")
    p.set_defaults(func=_cmd_calibrate)


# --- registry ---------------------------------------------------------------

_ADDERS: list[Callable[[argparse._SubParsersAction], None]] = [_add_scene, _add_calibrate]


def _register_optional(sub: argparse._SubParsersAction) -> None:
    """Subcommands whose modules live in their own files (run, inspect, study, ...)."""
    from importlib import import_module

    for module_name in ("hsim.cli_run", "hsim.cli_inspect", "hsim.cli_collect", "hsim.cli_train", "hsim.cli_study"):
        try:
            module = import_module(module_name)
        except ModuleNotFoundError as exc:
            if exc.name == module_name:
                continue
            raise
        module.add_parser(sub)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="hsim",
        description="hsim: closed-loop vision-guided manipulation in MuJoCo. SEA Net perception "
        "picks the next sub-task and its keypoints as pixels; calibrated back-projection makes "
        "them 3D targets; mink IK + ruckig trajectories drive a Panda arm; episodes log to MCAP.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for add in _ADDERS:
        add(sub)
    _register_optional(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except HsimError as exc:
        sys.stderr.write(f"hsim {args.command}: error: {exc}\n")
        return 2
    except KeyboardInterrupt:
        sys.stderr.write(f"hsim {args.command}: interrupted\n")
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
