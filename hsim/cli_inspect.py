"""``hsim inspect PATH``: summarise an episode log or a run folder (thin: parse, call, print)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def _cmd_inspect(args: argparse.Namespace) -> int:
    from hsim.inspect_log import format_inspection, inspect_path, write_frames, write_video

    info = inspect_path(args.path)
    if args.video is not None or args.frames is not None:
        if info["kind"] != "episode":
            from hsim.errors import InvalidConfig

            raise InvalidConfig(f"--video / --frames need one episode file, and {args.path} is a folder "
                                f"(pick one of its episode_*.mcap files)")
        if args.video is not None:
            info["video"] = write_video(args.path, args.video, camera=args.camera)
        if args.frames is not None:
            frames = write_frames(args.path, args.frames, camera=args.camera)
            frames.pop("files")
            info["frames"] = frames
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
    return 0


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "inspect",
        help="summarise an episode MCAP file or a run folder; export video / frames",
        description="For an episode file: duration, topics with counts and rates, the outcome, and the "
        "decision timeline (sub-task, pixels, 3D target, primitive result). For a run folder: a table of "
        "its episodes with the success rate from the episode files and summary.json. A truncated file is "
        "reported in one line with what could be recovered (exit code 2).",
    )
    p.add_argument("path", type=Path, help="an episode_<seed>.mcap file or a run folder (hsim run --out DIR)")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of text")
    p.add_argument("--video", type=Path, default=None, metavar="OUT.mp4",
                   help="write the camera stream with decision overlays as an MP4 (OpenCV mp4v)")
    p.add_argument("--frames", type=Path, default=None, metavar="DIR", help="write the same frames as PNGs into DIR")
    p.add_argument("--camera", default=None, help="camera for --video / --frames (default: the first in the log)")
    p.set_defaults(func=_cmd_inspect)
