"""``hsim robustness``: a checkpoint, not retrained, over named scene changes, with the oracle beside it.

Each variant of a variants file (:func:`hsim.world.randomize.load_variants`; the
project's own is ``scenes/<task>.variants.json``) is run for the same seeds
with the learned perception and with the oracle, so that every variant is
shown to be solvable and a drop is the perception's. ``default`` (no change)
comes first.

A variant that moves the camera is run the way a user would meet it: the
camera pose is drawn once for the variant (from its name), written into a copy
of the scene (``OUT/<variant>/<scene>.xml`` with the task file beside it), the
moved camera is calibrated with :func:`hsim.tools.calibrate.calibrate_scene`, and
the episodes run on that scene with ``--calibration``; the variant's other
changes are drawn per episode as usual.
"""

from __future__ import annotations

import json
import math
import shutil
import xml.etree.ElementTree as ET
import zlib
from collections.abc import Callable
from contextlib import ExitStack
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from hsim.errors import InvalidConfig
from hsim.outputs import check_output_folder
from hsim.tools.evaluation import format_rate, summary_rate
from hsim.loop.ray_cluster import RayConfig
from hsim.policies.registry import LEARNED_PERCEPTIONS
from hsim.policies.registry import REFERENCE_PERCEPTION as REF

DEFAULT_VARIANT = "default"


@dataclass(frozen=True)
class RobustnessRequest:
    """A robustness run.

    Attributes:
        scene: scene MJCF file, e.g. scenes/nut_assembly.xml.
        checkpoint: the checkpoint to test, not retrained (default: the one shipped beside the scene).
        perception: the perception tested beside the oracle.
        episodes: episodes per variant and perception; episode i uses seed SEED+i.
        seed: first seed (evaluation seeds start at 10000).
        variants: file of named scene changes (default: scenes/<task>.variants.json beside the scene).
        names: run only these variants (default: all, after "default").
        out_dir: output folder: one run folder per variant and perception, robustness.json, .md and .png.
        workers: parallel worker processes per run.
        oracle: run the oracle on every variant too.
        ray: run each variant's episodes on Ray actors (``--ray [ADDRESS]``, :mod:`hsim.loop.ray_pool`).
    """

    scene: Path = field(metadata={"positional": True})
    checkpoint: Path | None = None
    perception: str = field(default="seanet", metadata={"choices": LEARNED_PERCEPTIONS})
    episodes: int = 100
    seed: int = 10000
    variants: Path | None = None
    names: tuple[str, ...] | None = None
    out_dir: Path = field(default=Path("runs/robustness"), metadata={"flag": "--out"})
    workers: int | None = None
    oracle: bool = True
    ray: RayConfig | None = None

    def __post_init__(self) -> None:
        if self.episodes < 1:
            raise InvalidConfig(f"episodes must be >= 1, got {self.episodes}")
        if self.seed < 0:
            raise InvalidConfig(f"seed must be >= 0, got {self.seed}")
        if self.workers is not None and self.workers < 1:
            raise InvalidConfig(f"workers must be >= 1, got {self.workers}")

    @property
    def variants_path(self) -> Path:
        return Path(self.variants) if self.variants is not None else Path(self.scene).with_suffix(".variants.json")


def _raw_variants(path: Path) -> dict[str, Any]:
    from hsim.world.randomize import load_variants

    load_variants(path)  # validates every spec (one clear line on a bad file)
    return json.loads(path.read_text())["variants"]


def moved_camera_scene(scene_path: Path, camera_spec: dict[str, Any], variant: str,
                       out_dir: Path) -> tuple[Path, float, float]:
    """A copy of the scene (and its task file) with the perception camera moved as the variant draws it.

    The pose is drawn once, from the variant's name, and written into the MJCF as a fixed camera
    (``pos`` / ``quat`` in its parent body's frame), as a user moving the camera would edit it.

    Returns:
        (the moved scene's path, how far the camera moved in metres, how far it turned in degrees).
    """
    from hsim.world import randomize
    from hsim.scene import load
    from hsim.world.task import task_path_for

    spec = randomize.randomization_from_dict({"camera": camera_spec}, f"variant {variant}")
    scene = load(scene_path, randomization=spec)
    data = mujoco.MjData(scene.model)
    scene.reset(data, 0)
    drawn = randomize.sample(spec, zlib.crc32(variant.encode()) & 0x7FFFFFFF)
    before = scene.camera_model(data).T_world_cam
    randomize.apply(scene.model, data, scene.handles, drawn)
    after = scene.camera_model(data).T_world_cam
    moved_m = float(np.linalg.norm(after[:3, 3] - before[:3, 3]))
    turned_deg = math.degrees(math.acos(np.clip((np.trace(before[:3, :3].T @ after[:3, :3]) - 1) / 2, -1.0, 1.0)))
    cam = spec.camera.name
    cid = mujoco.mj_name2id(scene.model, mujoco.mjtObj.mjOBJ_CAMERA, cam)
    pos, quat = scene.model.cam_pos[cid].copy(), scene.model.cam_quat[cid].copy()  # in the parent body's frame
    tree = ET.parse(scene_path)
    element = next((e for e in tree.iter("camera") if e.get("name") == cam), None)
    if element is None:
        raise InvalidConfig(f"{scene_path}: no <camera name={cam!r}> to move")
    for attr in ("mode", "target", "xyaxes", "zaxis", "axisangle", "euler"):
        element.attrib.pop(attr, None)
    element.set("pos", " ".join(f"{v:.9g}" for v in pos))
    element.set("quat", " ".join(f"{v:.9g}" for v in quat))
    out_dir.mkdir(parents=True, exist_ok=True)
    moved = out_dir / scene_path.name
    tree.write(moved)
    shutil.copyfile(task_path_for(scene_path), task_path_for(moved))
    return moved, moved_m, turned_deg


def run_robustness(req: RobustnessRequest, progress: bool = True,
                   on_line: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Run every variant; returns (and writes) the table."""
    from hsim.loop import RunConfig, run_episodes
    from hsim.policies.registry import checkpoint_for
    from hsim.scene import load

    scene_path = Path(req.scene)
    task = load(scene_path).task
    checkpoint = checkpoint_for(req.perception, req.checkpoint, task)
    raw = _raw_variants(req.variants_path)
    names = list(req.names) if req.names else [DEFAULT_VARIANT, *raw]
    unknown = [n for n in names if n != DEFAULT_VARIANT and n not in raw]
    if unknown:
        raise InvalidConfig(f"{req.variants_path} has no variant {unknown[0]!r} (known: {', '.join(raw)})")
    out = check_output_folder(req.out_dir, what="robustness folder")  # before any work
    with ExitStack() as stack:
        if req.ray is not None:  # one Ray instance (or one join of the cluster) for every variant's runs
            from hsim.loop.ray_cluster import ray_session

            stack.enter_context(ray_session(req.ray, num_cpus=req.workers or min(2, req.episodes)))
        rows = []
        for name in names:
            spec = {} if name == DEFAULT_VARIANT else dict(raw[name])
            run_scene, calibration, variants_file = scene_path, None, None
            if "camera" in spec:
                from hsim.tools.calibrate import calibrate_scene

                run_scene, moved_m, turned_deg = moved_camera_scene(scene_path, spec.pop("camera"), name, out / name)
                calibration = out / name / "calibration.yaml"
                report = calibrate_scene(run_scene, out_path=calibration, progress=progress)
                camera_change = {"moved_mm": 1000 * moved_m, "turned_deg": turned_deg,
                                 "calibration_error_mm": report["position_err_mm"],
                                 "calibration_error_deg": report["rotation_err_deg"], "rms_px": report["rms_px"]}
                if on_line:
                    on_line(f"{name}: camera moved {1000 * moved_m:.1f} mm and turned {turned_deg:.2f} deg; recalibrated "
                            f"with hsim calibrate (RMS {report['rms_px']:.3f} px, {report['position_err_mm']:.2f} mm / "
                            f"{report['rotation_err_deg']:.3f} deg from the moved camera)")
            if spec:
                variants_file = out / name / "variant.json"
                variants_file.parent.mkdir(parents=True, exist_ok=True)
                variants_file.write_text(json.dumps({"variants": {name: spec}}, indent=2))
            row: dict[str, Any] = {"variant": name}
            if "camera" in (raw.get(name) or {}):
                row["camera"] = camera_change
            for perception in [req.perception] + ([REF] if req.oracle else []):
                config = RunConfig(scene=run_scene, perception=perception,
                                   checkpoint=checkpoint if perception != REF else None, episodes=req.episodes,
                                   seed=req.seed, out_dir=out / name / perception,
                                   workers=req.workers or min(2, req.episodes), log=False, calibration=calibration,
                                   variant=name if variants_file else None, variants=variants_file,
                                   overwrite=True, ray=req.ray)  # the study's own folders: a new study replaces the last
                summary = run_episodes(config, progress=progress)
                row[perception] = {**summary_rate(summary), "failures_by_kind": summary["failures_by_kind"]}
            rows.append(row)
            if on_line:
                on_line(format_row(row, req.perception))
    result = {"scene": str(scene_path), "checkpoint": None if checkpoint is None else str(checkpoint),
              "perception": req.perception, "episodes": req.episodes, "seeds": [req.seed, req.seed + req.episodes - 1],
              "variants_file": str(req.variants_path), "rows": rows}
    (out / "robustness.json").write_text(json.dumps(result, indent=2))
    (out / "robustness.md").write_text(format_table(result))
    from hsim.tools.plots import robustness_plot

    result["plot"] = str(robustness_plot(out / "robustness.png", result))
    return result


def format_row(row: dict[str, Any], perception: str) -> str:
    oracle = row.get(REF)
    return (f"{row['variant']:<22} {perception} {format_rate(row[perception])}"
            + (f"   oracle {format_rate(oracle)}" if oracle else ""))


def format_table(result: dict[str, Any]) -> str:
    p = result["perception"]
    has_oracle = any(REF in r for r in result["rows"])
    lines = [f"Robustness of `{result['checkpoint']}` ({p}, not retrained) on {result['scene']}, "
             f"seeds {result['seeds'][0]}-{result['seeds'][1]}, variants from `{result['variants_file']}`.", "",
             f"| variant | {p} | " + ("oracle | " if has_oracle else "") + f"{p} failures |",
             "|---|---|" + ("---|" if has_oracle else "") + "---|"]
    for r in result["rows"]:
        fails = ", ".join(f"{k} {v}" for k, v in r[p]["failures_by_kind"].items()) or "-"
        lines.append(f"| {r['variant']} | {format_rate(r[p])} | " + (f"{format_rate(r[REF])} | " if has_oracle
                                                                    else "") + f"{fails} |")
    return "\n".join(lines) + "\n"


__all__ = ["RobustnessRequest", "format_table", "moved_camera_scene", "run_robustness"]
