"""``hsim inspect PATH``: summarise an episode log or a run folder (flags from
:class:`hsim.tools.inspect_log.InspectRequest`)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from hsim.cli.args import add_config_arguments, add_json_flag, config_from_args
from hsim.tools.inspect_log import InspectRequest

HELP = "summarise an episode MCAP file or a run folder; export video / frames"


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "inspect", help=HELP,
        description="For an episode file: duration, topics with counts and rates, the outcome, and the "
        "decision timeline (sub-task, pixels, 3D target, primitive result). For a run folder: a table of "
        "its episodes with the success rate from the episode files and summary.json. A truncated file is "
        "reported in one line with what could be recovered (exit code 2).",
    )
    add_config_arguments(p, InspectRequest)
    add_json_flag(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from hsim.errors import InvalidConfig
    from hsim.tools.inspect_log import check_exports, format_inspection, inspect_path, write_frames, write_video

    req = config_from_args(InspectRequest, args)
    check_exports(req)
    info = inspect_path(req.path)
    if req.video is not None or req.frames is not None:
        if info["kind"] != "episode":
            raise InvalidConfig(f"--video / --frames need one episode file, and {req.path} is a folder "
                                f"(pick one of its episode_*.mcap files)")
        if req.video is not None:
            info["video"] = write_video(req.path, req.video, camera=req.camera)
        if req.frames is not None:
            frames = write_frames(req.path, req.frames, camera=req.camera)
            frames.pop("files")
            info["frames"] = frames
    if req.foxglove_layout is not None:
        from hsim.tools.foxglove_layout import layout_for_log, write_layout

        source = req.path if info["kind"] == "episode" else _first_episode(info)
        info["foxglove_layout"] = {"path": str(write_layout(layout_for_log(source), req.foxglove_layout)),
                                   "from": str(source)}
    if args.json:
        sys.stdout.write(json.dumps(info, indent=2, default=str) + "\n")
        return 0
    print(format_inspection(info))
    if "video" in info:
        v = info["video"]
        print(f"video: {v['path']} ({v['frames']} frames of {v['camera']}, {v['width']}x{v['height']}, {v['fps']:.1f} fps)")
    if "frames" in info:
        f = info["frames"]
        print(f"frames: {f['frames']} PNGs of {f['camera']} in {f['dir']}")
    if "foxglove_layout" in info:
        print(f"foxglove layout: {info['foxglove_layout']['path']} (for the logs of {info['foxglove_layout']['from']}; "
              f"Foxglove: Layouts, Import from file)")
    return 0


def _first_episode(info: dict) -> Path:
    """The first readable episode file of a run folder's inspection."""
    from hsim.errors import McapReadError

    for row in info["rows"]:
        if row.get("file") and row.get("status") in ("complete", "truncated", "no outcome"):
            return Path(info["path"]) / row["file"]
    raise McapReadError(f"{info['path']}: no readable episode file to make a Foxglove layout from")
