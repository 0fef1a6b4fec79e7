"""The training state beside a checkpoint: where it lies, what it was made from, when a resume is refused.

``hsim train --out runs/seanet.pt`` keeps ``runs/seanet.train-state.pt``
(:func:`train_state_path`) while it trains: the loop's state
(:class:`perception.learning.train_state.TrainState`) after every periodic validation
(every ``--eval-every`` steps), written atomically, and removed once the
checkpoint is written. ``hsim train ... --resume`` continues from it to the
same end; on CPU with the same number of torch threads the checkpoint is
bit-identical to the one an uninterrupted training writes.

The state carries a fingerprint of what made it (:func:`input_fingerprint`,
:func:`image_fingerprint`), checked before any work and again once the
demonstrations are re-rendered; a resume with other training settings, other
demonstrations, another scene or task file, or training images that came out
differently is refused in one line (:class:`~hsim.errors.TrainStateError`)
naming what differs. The torch thread count (``--threads``) and the progress
bars are not part of it: they change no recipe, though another thread count
makes the resumed weights only close to, not identical with, an uninterrupted
run's.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from hsim.errors import TrainStateError
from hsim.world.task import task_path_for

STATE_SUFFIX = ".train-state.pt"

#: TrainRequest fields that shape the training images (the rest say where things are).
RECIPE_FIELDS = ("max_demos", "frame_stride", "appearances", "val_fraction", "turn_objects", "window_s")
#: TaskTrainConfig fields that change no result.
NOT_RECIPE = ("progress", "num_threads", "device")

#: What each fingerprint part is, as a refusal names it.
PARTS = {
    "settings": "other training settings (flags)",
    "scene": "another scene or task file",
    "demonstrations": "other demonstrations",
    "images": "training images that come out differently now (another MuJoCo or renderer?)",
}


def train_state_path(out_path: str | Path) -> Path:
    """The training state of the checkpoint ``out_path``: ``runs/seanet.pt`` -> ``runs/seanet.train-state.pt``."""
    return Path(out_path).with_suffix(STATE_SUFFIX)


def _sha256_file(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _sha256_json(value: Any) -> str:
    return hashlib.sha256(json.dumps(value, sort_keys=True, default=str).encode()).hexdigest()


def input_fingerprint(request: Any, config: Any, demos: list[Path]) -> dict[str, str]:
    """Fingerprints of what a training starts from: its settings (``request``'s recipe fields and the
    training config but :data:`NOT_RECIPE`), the scene and task files' bytes, and the demonstrations used
    (name and bytes of each, in order)."""
    settings = {"request": {k: getattr(request, k) for k in RECIPE_FIELDS},
                "config": {k: v for k, v in asdict(config).items() if k not in NOT_RECIPE}}
    scene = Path(request.scene)
    task = task_path_for(scene)
    scene_parts = [_sha256_file(scene), _sha256_file(task) if task.exists() else None]
    return {"settings": _sha256_json(settings), "scene": _sha256_json(scene_parts),
            "demonstrations": _sha256_json([[Path(d).name, _sha256_file(Path(d))] for d in demos])}


def image_fingerprint(train: Any, vals: dict[str, Any]) -> str:
    """A fingerprint of the training and validation sets' arrays (images, pixels, labels, visibility)."""
    h = hashlib.sha256()
    for name, data in [("train", train), *sorted(vals.items())]:
        h.update(name.encode())
        for arr in (data.images_rgb, data.keypoints_uv, data.labels, data.visible, data.gripper_opening):
            if arr is not None:
                a = np.ascontiguousarray(arr)
                h.update(f"{a.dtype}{a.shape}".encode())
                h.update(a.data)
    return h.hexdigest()


def check_fingerprint(path: Path, recorded: dict[str, str], current: dict[str, str]) -> None:
    """Refuse a resume whose inputs differ from the recorded ones (the parts ``current`` has).

    Raises:
        TrainStateError: naming the first part that differs and the two ways on.
    """
    for part, what in PARTS.items():
        if part in current and recorded.get(part) != current[part]:
            raise TrainStateError(f"cannot resume from {path}: it was made by a training on {what}; resume with "
                                  f"the interrupted training's own command, or delete {path} to start again")


def read_train_state(path: Path) -> Any:
    """The :class:`~perception.learning.train_state.TrainState` in ``path``; TrainStateError when it is unreadable."""
    from perception.learning.train_state import load_train_state

    try:
        return load_train_state(path)
    except (ValueError, OSError) as exc:
        raise TrainStateError(f"{exc}; delete {path} to start the training again") from None


__all__ = ["PARTS", "STATE_SUFFIX", "check_fingerprint", "image_fingerprint", "input_fingerprint",
           "read_train_state", "train_state_path"]
