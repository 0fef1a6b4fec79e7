"""A shipped heightmap checkpoint, not retrained, with the perception camera at other resolutions.

SEA Net reads a calibrated top-down heightmap whose grid is in metres (the
checkpoint records it); the camera is an input to it. For each resolution
this writes a copy of the scene whose task file asks for that camera size
(nothing else changed: the same camera, pose and field of view), runs SEA
Net with the scene's shipped checkpoint on the same evaluation seeds, and
prints success per resolution beside the training resolution's, in one run.

    python benchmarks/camera_resolution.py                         # 96x96, 192x144, 256x256; 100 seeds each
    python benchmarks/camera_resolution.py --sizes 128x128 320x240 --episodes 20
    python benchmarks/camera_resolution.py --scene scenes/pick_place_can.xml --json

Exit 2 with one line on bad input (a size outside 16-2048 pixels, a scene without a heightmap checkpoint).
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
DEFAULT_SIZES = ("128x128", "96x96", "192x144", "256x256")


def parse_size(text: str) -> tuple[int, int]:
    """``WIDTHxHEIGHT`` in pixels -> (width, height)."""
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise ValueError(f"size {text!r} is not WIDTHxHEIGHT (e.g. 192x144)") from None
    if not (16 <= w <= 2048 and 16 <= h <= 2048):
        raise ValueError(f"size {text!r} is outside 16-2048 pixels a side")
    return w, h


def resized_scene(scene: Path, width_px: int, height_px: int, folder: Path) -> Path:
    """A copy of ``scene`` in ``folder`` whose task's perception camera renders ``width_px`` x ``height_px``."""
    task_name = scene.name.removesuffix(".xml") + ".task.json"
    task = json.loads(scene.with_name(task_name).read_text())
    task["camera"]["width"], task["camera"]["height"] = width_px, height_px
    folder.mkdir(parents=True, exist_ok=True)
    for extra in scene.parent.glob(scene.name.removesuffix(".xml") + ".*.json"):  # (randomisation etc.)
        if extra.name != task_name:
            shutil.copyfile(extra, folder / extra.name)
    shutil.copyfile(scene, folder / scene.name)
    (folder / task_name).write_text(json.dumps(task, indent=1))
    return folder / scene.name


def run_size(scene: Path, checkpoint: Path, size: tuple[int, int], args: argparse.Namespace,
             root: Path) -> dict[str, Any]:
    from hsim.loop import RunConfig, run_episodes

    w, h = size
    path = resized_scene(scene, w, h, root / f"{w}x{h}")
    t0 = time.perf_counter()
    summary = run_episodes(RunConfig(scene=path, perception="seanet", checkpoint=checkpoint, episodes=args.episodes,
                                     seed=args.seed, workers=args.workers, out_dir=root / f"run_{w}x{h}", log=False),
                           progress=not args.json)
    return {"size": f"{w}x{h}", "successes": summary["successes"], "episodes": summary["episodes"],
            "failures_by_kind": summary["failures_by_kind"], "wall_s": round(time.perf_counter() - t0, 1)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scene", type=Path, default=REPO / "scenes" / "nut_assembly.xml")
    ap.add_argument("--sizes", nargs="+", default=list(DEFAULT_SIZES), help="WIDTHxHEIGHT each (default: %(default)s)")
    ap.add_argument("--episodes", type=int, default=100)
    ap.add_argument("--seed", type=int, default=10000, help="first evaluation seed (default: %(default)s)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--json", action="store_true", help="print the figures as JSON")
    args = ap.parse_args(argv)

    from hsim.errors import HsimError
    from hsim.policies.checkpoints import default_checkpoint, reads_camera_pixels
    from hsim.scene import load

    try:
        sizes = [parse_size(s) for s in args.sizes]
        task = load(args.scene).task
        checkpoint = default_checkpoint(task)
        if not checkpoint.is_file():
            raise ValueError(f"{args.scene} has no shipped checkpoint ({checkpoint})")
        import torch

        meta = torch.load(checkpoint, map_location="cpu", weights_only=True).get("meta", {})
        if reads_camera_pixels(meta):
            raise ValueError(f"{checkpoint} reads the camera's pixels, not a heightmap: it is bound to "
                             f"{meta.get('image_hw')}")
    except (ValueError, HsimError) as exc:
        print(f"camera_resolution: error: {exc}", file=sys.stderr)
        return 2
    rows = []
    with tempfile.TemporaryDirectory(prefix="hsim-resolution-") as tmp:
        for size in sizes:
            rows.append(run_size(args.scene, checkpoint, size, args, Path(tmp)))
    result = {"scene": str(args.scene), "checkpoint": str(checkpoint), "trained_image_hw": meta.get("image_hw"),
              "seeds": [args.seed, args.seed + args.episodes - 1], "rows": rows}
    if args.json:
        print(json.dumps(result, indent=1))
    else:
        print(f"{checkpoint.name} (trained with the camera at {meta.get('image_hw')[1]}x{meta.get('image_hw')[0]}), "
              f"seeds {args.seed}-{args.seed + args.episodes - 1}")
        print("| camera (w x h) | success | failures |\n|---|---|---|")
        for r in rows:
            print(f"| {r['size']} | {r['successes']}/{r['episodes']} | {r['failures_by_kind'] or '-'} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
