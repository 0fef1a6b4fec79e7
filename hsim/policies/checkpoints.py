"""Perception checkpoints for a task: where the default lies, what a checkpoint records, the checks.

A checkpoint holds the weights and what they were made for (scene, task,
sub-tasks, keypoints, camera and image size, the view its network reads,
training seeds, hsim version). A heightmap network is bound to its grid, not
to the camera's resolution (:func:`check_meta`).
Loading one for another task, or one of another model kind than the
perception asked for, fails with one clear line (:class:`CheckpointError`).
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from hsim.errors import CheckpointError
from hsim.world.task import Task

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


def reads_camera_pixels(meta: Mapping[str, Any]) -> bool:
    """Whether a checkpoint's network reads the camera's pixels as they are (a ``camera`` view, or no view
    recorded: the thesis's RGB) rather than a calibrated view of the scene (a ``heightmap``)."""
    view = meta.get("view")
    return not isinstance(view, Mapping) or view.get("kind") != "heightmap"


def check_meta(meta: dict[str, Any], task: Task, path: Path) -> None:
    """Raise CheckpointError unless the checkpoint was made for ``task``.

    A network that reads a heightmap is bound to the heightmap's grid (in metres, recorded with the
    checkpoint's view), not to the camera: the camera is an input to the heightmap, so a camera of another
    resolution, or one mounted elsewhere and calibrated, keeps the checkpoint. A network that reads the
    camera's pixels is bound to their size too.
    """
    want = task_meta(task)
    keys = ("task", "subtasks", "keypoints", "camera") + (("image_hw",) if reads_camera_pixels(meta) else ())
    for key in keys:
        got = meta.get(key)
        if isinstance(got, tuple):
            got = list(got)
        if got != want[key]:
            raise CheckpointError(
                f"{path} was trained for {key} {meta.get(key)!r}, but this scene's task has {want[key]!r}; "
                f"train one for it with `hsim train` or pass the right --checkpoint"
            )


def load_for_task(path: Path, task: Task, kind: str, perception_of_kind: Mapping[str, str]) -> tuple[Any, dict[str, Any]]:
    """(model, meta) of the checkpoint at ``path``, checked to hold a ``kind`` model made for ``task``.

    Args:
        perception_of_kind: model kind -> the ``--perception`` name that runs it (for the message
            when the kinds differ).
    """
    if not path.is_file():
        raise CheckpointError(f"checkpoint {path} does not exist (train one with `hsim train`, or pass --checkpoint)")
    from perception.learning.training import load_checkpoint

    try:
        model, meta = load_checkpoint(path)
    except ValueError as exc:
        raise CheckpointError(str(exc).splitlines()[0]) from None
    if model.kind != kind:
        raise CheckpointError(f"{path} holds a {model.kind} model, not {kind}; run it with "
                              f"--perception {perception_of_kind.get(model.kind, model.kind)}")
    check_meta(meta, task, path)
    return model, meta
