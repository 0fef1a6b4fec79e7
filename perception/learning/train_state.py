"""A training run's resumable state: what a stopped :func:`~perception.learning.task_training.train_on_task`
needs to go on exactly where it was.

:class:`TrainState` is the loop after one of its periodic validations: the
model's weights, the optimiser's moments, the learning-rate schedule, the step,
both random generators (numpy's, which orders the batches and draws the
augmentations, and torch's), the batch order still pending, the best weights so
far with their metrics, and the history. A training resumed from it makes the
same batches, augmentations and updates as one that never stopped, so on CPU
with the same number of torch threads its final weights are bit-identical
(``tests/test_train_resume.py`` checks it); with another thread count the
float reductions are summed in another order and the weights only agree
closely.

:func:`save_train_state` writes it atomically (a temporary file, flushed to the
disk, then renamed over the old one), so a stop at any instant leaves either
the previous state or the new one, never a partial file.
:func:`load_train_state` reads it back with ``weights_only=True`` (no pickle
code runs) after checking the archive's CRCs; the loop's plain values travel
as JSON inside it.

``fingerprint`` is the caller's: what the state was made from (configuration,
data), so that a resume on other inputs can be refused.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

FORMAT = "hsim-train-state-1"


@dataclass
class TrainState:
    """The training loop right after the validation of ``step``.

    Attributes:
        step: optimiser steps done; steps: the run's total.
        model / optimizer / scheduler: their ``state_dict()`` (copies).
        torch_rng: ``torch.get_rng_state()``; numpy_rng: the numpy generator's ``bit_generator.state``.
        order: (M,) int64 training-frame indices drawn but not yet batched.
        loss_total / loss_seen: the running training-loss sum and sample count since the last validation.
        best_score: the kept weights' score (-1 before any); best_weights: their state_dict, or None.
        best_step / best / best_by_set: the kept weights' step and metrics (``TaskMetrics.as_dict()``).
        history: one entry per validation so far.
        wall_s: training wall time spent so far, seconds.
        fingerprint: what the training was made from (the caller's, checked on resume).
    """

    step: int
    steps: int
    model: dict[str, Any]
    optimizer: dict[str, Any]
    scheduler: dict[str, Any]
    torch_rng: torch.Tensor
    numpy_rng: dict[str, Any]
    order: np.ndarray
    loss_total: float = 0.0
    loss_seen: int = 0
    best_score: float = -1.0
    best_weights: dict[str, Any] | None = None
    best_step: int = 0
    best: dict[str, Any] | None = None
    best_by_set: dict[str, dict[str, Any]] = field(default_factory=dict)
    history: list[dict[str, Any]] = field(default_factory=list)
    wall_s: float = 0.0
    fingerprint: dict[str, str] = field(default_factory=dict)


_TENSORS = ("model", "optimizer", "scheduler", "torch_rng", "best_weights")
_PLAIN = ("step", "steps", "numpy_rng", "loss_total", "loss_seen", "best_score", "best_step", "best", "best_by_set",
          "history", "wall_s", "fingerprint")


def save_train_state(path: str | Path, state: TrainState) -> Path:
    """Write ``state`` to ``path`` atomically (temporary file, fsync, rename); returns the path.

    Raises OSError (a full disk, a folder gone); the temporary file is removed then and the
    previous state, if any, stays as it was.
    """
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    blob: dict[str, Any] = {"format": FORMAT, **{k: getattr(state, k) for k in _TENSORS},
                            "order": torch.from_numpy(np.asarray(state.order, np.int64).copy()),
                            "plain": json.dumps({k: getattr(state, k) for k in _PLAIN})}
    try:
        with open(tmp, "wb") as f:
            torch.save(blob, f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


def load_train_state(path: str | Path) -> TrainState:
    """Read a state written by :func:`save_train_state`.

    Raises:
        ValueError: the file is damaged, not such a state, or incomplete (the message names it).
    """
    from perception.learning.training import _check_archive

    path = Path(path)
    _check_archive(path)
    try:
        blob = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001 - any unreadable file
        raise ValueError(f"cannot read training state {path}: {type(exc).__name__}: "
                         f"{' '.join(str(exc).split())[:160]}") from None
    if not isinstance(blob, dict) or blob.get("format") != FORMAT:
        raise ValueError(f"{path} is not an hsim training state")
    try:
        plain = json.loads(blob["plain"])
        return TrainState(**{k: blob[k] for k in _TENSORS}, order=blob["order"].numpy().astype(np.int64),
                          **{k: plain[k] for k in _PLAIN})
    except (KeyError, TypeError, ValueError, AttributeError) as exc:
        raise ValueError(f"{path} is an incomplete training state ({type(exc).__name__}: {exc})") from None


__all__ = ["FORMAT", "TrainState", "load_train_state", "save_train_state"]
