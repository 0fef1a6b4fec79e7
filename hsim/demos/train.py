"""``hsim train``: SEA Net (or the Transporter baseline) from self-labelled demonstrations, checkpoint with its provenance."""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from hsim import __version__
from hsim.errors import HsimError
from hsim.demos.labelling import DEFAULT_WINDOW_S, demo_files, label_demo, label_report, to_dataset
from hsim.scene import load
from hsim.policies.checkpoints import task_meta

VAL_FRACTION = 0.2


@dataclass(frozen=True)
class TrainRequest:
    """What to train on and where the checkpoint goes.

    Attributes:
        scene: scene MJCF file, e.g. scenes/nut_assembly.xml.
        demos: folder written by hsim collect.
        out: checkpoint to write (default runs/seanet.pt, or runs/transporter.pt with --model transporter).
        max_demos: use only the first N successful demonstrations.
        frame_stride: train on every n-th frame of each demonstration (validation uses all).
        window_s: gripper actuations shorter than this are noise when segmenting (Algorithm 2's window).
    """

    scene: Path = field(metadata={"positional": True})
    demos: Path = Path("runs/demos")
    out: Path | None = None
    max_demos: int | None = None
    frame_stride: int = 2
    window_s: float = field(default=DEFAULT_WINDOW_S, metadata={"cli": False})

    def __post_init__(self) -> None:
        if self.frame_stride < 1:
            raise HsimError(f"frame stride must be >= 1, got {self.frame_stride}")
        if self.max_demos is not None and self.max_demos < 2:
            raise HsimError(f"max demos must be >= 2 (one to train, one to validate), got {self.max_demos}")

    def out_path(self, model: str) -> Path:
        return self.out if self.out is not None else Path(f"runs/{model.replace('_', '')}.pt")


def train_from_demos(request: TrainRequest, config: Any = None, progress: bool = True) -> dict[str, Any]:
    """Label the demonstrations, hold out the last 20% of them, train, write the checkpoint.

    Returns a report: label agreement, frame counts, validation metrics per
    epoch and of the kept model, wall times.
    """
    from perception.task_training import TaskTrainConfig, train_on_task
    from perception.training import save_checkpoint

    config = config or TaskTrainConfig(progress=progress)
    scene_path, demos_dir, max_demos = request.scene, request.demos, request.max_demos
    window_s, frame_stride = request.window_s, request.frame_stride
    out_path = request.out_path(config.model)
    t0 = time.perf_counter()
    scene = load(scene_path)
    task = scene.task
    files = demo_files(demos_dir)
    demos = []
    iterator = files
    if progress:
        from tqdm import tqdm

        iterator = tqdm(files, desc="label demonstrations", unit="demo", leave=False)
    for f in iterator:
        d = label_demo(f, task, window_s)
        if d.success:
            demos.append(d)
    if max_demos is not None:
        demos = demos[:max_demos]
    if len(demos) < 2:
        raise HsimError(f"{demos_dir}: need at least 2 successful demonstrations to train and validate, found {len(demos)}")
    n_val = max(1, int(round(VAL_FRACTION * len(demos))))
    train_demos, val_demos = demos[:-n_val], demos[-n_val:]
    labelling_s = time.perf_counter() - t0
    train_set, val_set = to_dataset(train_demos, task), to_dataset(val_demos, task)
    if frame_stride > 1:  # neighbouring frames are near duplicates; validation keeps every frame
        from perception.keypoint_data import KeypointDataset

        keep = np.arange(0, len(train_set), frame_stride)
        train_set = KeypointDataset(train_set.images_rgb[keep], train_set.keypoints_uv[keep], train_set.labels[keep],
                                    train_set.visible[keep], train_set.groups[keep], train_set.keypoint_names)
    subtask_keypoints = [[task.keypoint_index(k) for k in st.keypoints] for st in task.subtasks]
    subtask_roles = None
    if config.model == "transporter":
        from perception.baselines import transporter_roles

        try:
            subtask_roles = [list(transporter_roles(st.primitive, len(st.keypoints))) for st in task.subtasks]
        except ValueError as exc:
            raise HsimError(str(exc)) from None
    result = train_on_task(train_set, val_set, subtask_keypoints, config, subtask_roles)
    meta = {
        **task_meta(task),
        "scene": str(scene_path),
        "hsim_version": __version__,
        "train_seeds": [d.seed for d in train_demos],
        "val_seeds": [d.seed for d in val_demos],
        "train_frames": len(train_set),
        "frame_stride": frame_stride,
        "val_frames": len(val_set),
        "train_config": asdict(config),
        "val_metrics": result.best.as_dict() if result.best else None,
        "best_epoch": result.best_epoch,
        "labelling": label_report(demos),
    }
    save_checkpoint(out_path, result.model, meta)
    report = {
        "checkpoint": str(out_path),
        "checkpoint_mb": round(out_path.stat().st_size / 1e6, 2),
        "demonstrations": len(demos),
        "train_demos": len(train_demos),
        "val_demos": len(val_demos),
        "labelling": meta["labelling"],
        "history": result.history,
        "best_epoch": result.best_epoch,
        "stopped_early": result.stopped_early,
        "val_metrics": meta["val_metrics"],
        "labelling_s": round(labelling_s, 1),
        "training_s": round(result.wall_s, 1),
        "total_s": round(time.perf_counter() - t0, 1),
    }
    report_path = out_path.with_suffix(".report.json")
    report_path.write_text(json.dumps(report, indent=2, default=float))
    return report


def format_train_report(report: dict[str, Any]) -> str:
    m = report["val_metrics"] or {}
    lab = report["labelling"]
    heads = ", ".join(f"{100 * h:.0f}%" for h in m.get("per_head_strict", []))
    cls = m.get("classification", np.nan)
    cls_text = "no class head (the task's order picks the sub-task)" if cls is None or np.isnan(cls) \
        else f"classification {100 * cls:.1f}%"
    return "\n".join([
        f"wrote {report['checkpoint']} ({report['checkpoint_mb']} MB), best epoch {report['best_epoch']}",
        f"demonstrations: {report['train_demos']} train, {report['val_demos']} validation; "
        f"{lab['frames']} frames; segmentation agrees with the expert on {100 * lab['segmentation_agreement']:.2f}% of frames",
        f"validation: overall {100 * m.get('overall_strict', np.nan):.1f}% at 2 px, {100 * m.get('overall_lenient', np.nan):.1f}% at 20 px, "
        f"{cls_text}; per head at 2 px: {heads}",
        f"time: labelling {report['labelling_s']} s, training {report['training_s']} s",
    ])
