"""Loading perception checkpoints for a task, with the checks a user needs.

A checkpoint holds the weights and what they were made for (scene, task,
sub-tasks, keypoints, camera and image size, training seeds, hsim version).
Loading one for another task, or a Transporter baseline's where SEA Net is
asked for (and the other way round), fails with one clear line.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from hsim.errors import CheckpointError
from hsim.task import Task

CHECKPOINT_SUFFIX = ".seanet.pt"


def default_checkpoint(task: Task) -> Path:
    """The checkpoint shipped beside the task's scene: ``scenes/<scene>.seanet.pt``."""
    if task.source is None:
        raise CheckpointError("the task has no file, so it has no default checkpoint; pass --checkpoint")
    return task.source.with_name(task.source.name.replace(".task.json", CHECKPOINT_SUFFIX))


def task_meta(task: Task) -> dict[str, Any]:
    """What a checkpoint records about the task it was trained for."""
    return {
        "task": task.name,
        "subtasks": list(task.subtask_names),
        "keypoints": list(task.keypoint_names),
        "camera": task.camera.name,
        "image_hw": [task.camera.height, task.camera.width],
    }


def check_meta(meta: dict[str, Any], task: Task, path: Path) -> None:
    want = task_meta(task)
    for key in ("task", "subtasks", "keypoints", "camera", "image_hw"):
        got = meta.get(key)
        if isinstance(got, tuple):
            got = list(got)
        if got != want[key]:
            raise CheckpointError(
                f"{path} was trained for {key} {meta.get(key)!r}, but this scene's task has {want[key]!r}; "
                f"train one for it with `hsim train` or pass the right --checkpoint"
            )


PERCEPTION_OF_KIND = {"sea_net": "seanet", "transporter": "transporter"}


def load_for_task(path: Path | None, task: Task, kind: str = "sea_net") -> tuple[Any, dict[str, Any], Path]:
    """(model, meta, path) of a checkpoint of model ``kind`` checked against ``task``.

    ``path`` None means the shipped default, which exists for SEA Net only.
    """
    if path is None and kind != "sea_net":
        raise CheckpointError(f"--perception {PERCEPTION_OF_KIND.get(kind, kind)} needs --checkpoint (train one with "
                              f"`hsim train SCENE --model {kind}`); only SEA Net ships a default")
    path = Path(path) if path is not None else default_checkpoint(task)
    if not path.is_file():
        raise CheckpointError(f"checkpoint {path} does not exist (train one with `hsim train`, or pass --checkpoint)")
    from perception.training import load_checkpoint

    try:
        model, meta = load_checkpoint(path)
    except ValueError as exc:
        raise CheckpointError(str(exc).splitlines()[0]) from None
    if model.kind != kind:
        raise CheckpointError(f"{path} holds a {model.kind} model, not {kind}; run it with "
                              f"--perception {PERCEPTION_OF_KIND.get(model.kind, model.kind)}")
    check_meta(meta, task, path)
    return model, meta, path


class SeaNetPolicy:
    """Factory for :class:`perception.sea_net_policy.SeaNetPolicy` from a checkpoint."""

    @staticmethod
    def check_checkpoint(path: Path | None, task: Task) -> Path:
        """Fail fast (before any episode) on a missing or mismatched checkpoint."""
        _model, _meta, path = load_for_task(path, task)
        return path

    @staticmethod
    def from_checkpoint(path: Path | None, task: Task, num_threads: int | None = None):  # noqa: ANN205
        import os

        from perception.sea_net_policy import PolicyConfig
        from perception.sea_net_policy import SeaNetPolicy as Policy

        model, meta, path = load_for_task(path, task)
        subtask_keypoints = [[task.keypoint_index(k) for k in st.keypoints] for st in task.subtasks]
        threads = num_threads or min(2, os.cpu_count() or 1)
        return Policy(model, list(task.subtask_names), subtask_keypoints,
                      (task.camera.height, task.camera.width), PolicyConfig(num_threads=threads),
                      checkpoint_path=str(path))

