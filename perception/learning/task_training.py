"""Training SEA Net on a robot task's self-labelled demonstrations.

The thesis's SEA Net has one output channel per keypoint and a
classification head that says which sub-task comes next. Here the channels
are the task's keypoints (nut handle, nut centre, peg top, ...) and the
classes are the task's sub-tasks plus "done"; the head keeps one output per
channel (as :class:`~perception.networks.sea_net.SeaNet` builds it) and classes index
its first ``S + 1`` outputs, so ``S + 1 <= K`` is required.

The closed-loop baseline, the Transporter pick net (``model="transporter"``),
trains on the same frames without a class head: its channels are *roles*
(:func:`role_targets`): the pick point and the nut centre on pick frames,
the place point on place frames; done frames have no role and teach it
nothing.

Everything here is torch and numpy on a :class:`KeypointDataset`; the
simulator never appears. :func:`train_on_task` wires the loop, whose state and
steps are :mod:`perception.learning.task_training_loop`.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from perception.data.keypoint_data import KeypointDataset
from perception.geometry.views import ViewSpec
from perception.learning.task_supervision import (  # noqa: F401 - the names users of task training import from here
    TaskMetrics,
    TaskTrainResult,
    augment_batch,
    build_task_model,
    in_camera_pixels,
    predict_frames,
    role_metrics,
    role_targets,
    task_metrics,
)
from perception.learning.task_train_config import TaskTrainConfig
from perception.learning.task_training_loop import (evaluate_sets, loop_state, progress_bar, restore_loop, start_loop,
                                                    stop_now, task_targets, train_step, validate, validation_line)
from perception.learning.train_state import TrainState


def train_on_task(train: KeypointDataset, val: KeypointDataset | dict[str, KeypointDataset] | None,
                  subtask_keypoints: list[list[int]], config: TaskTrainConfig = TaskTrainConfig(),
                  subtask_roles: list[list[int]] | None = None, view: ViewSpec | None = None,
                  resume: TrainState | None = None,
                  on_state: Callable[[TrainState], None] | None = None) -> TaskTrainResult:
    """Train for ``config.steps`` optimiser steps, validating every ``eval_every``; keep the best weights.

    Args:
        train: training samples in the view's pixels.
        val: one validation set, or several by name (e.g. the scene's own appearance and drawn
            ones); the kept weights maximise the mean strict overall accuracy over them.
        view: the perception view the images are in (default: the camera's RGB); metrics are
            computed in the camera's pixels either way.
        resume: a state ``on_state`` was given by an earlier call with the same data and
            config: the training goes on from its step to the same end, with the same batches,
            augmentations and updates (bit-identical weights on CPU with the same thread count).
        on_state: called after every periodic validation but the last with the loop's state
            (:class:`~perception.learning.train_state.TrainState`, copies), e.g. to save it
            (:func:`~perception.learning.train_state.save_train_state`). An exception it raises stops
            the training (a test's stand-in for Ctrl-C).

    SEA Net trains on every frame; the Transporter baseline on the frames
    that have a role (:func:`role_targets`; ``subtask_roles`` is then required).
    """
    view = view or ViewSpec()
    vals = val if isinstance(val, dict) else ({} if val is None else {"val": val})
    targets = task_targets(train, vals, subtask_keypoints, config, subtask_roles)
    loop = start_loop(train, config, targets)
    periodic = {name: v if config.val_stride == 1 else v.subset(np.arange(0, len(v), config.val_stride))
                for name, v in vals.items()}
    if resume is not None:
        restore_loop(loop, resume, config)
    result = loop.result
    loop.started_s = time.perf_counter()
    bar = progress_bar(config, loop.first_step)
    try:
        for step in range(loop.first_step, config.steps + 1):
            loss = train_step(loop, train, config, view, targets)
            if bar is not None:
                bar.update(1)
                bar.set_postfix(loss=f"{float(loss.detach()):.3f}")
            if step % config.eval_every and step != config.steps:
                continue
            metrics = validate(loop, step, periodic, targets, view)
            if bar is not None:
                bar.write(validation_line(result.history[-1], metrics, targets))
            stop = stop_now(loop, config, metrics)
            if stop:
                result.stopped_at_step = step
            if on_state is not None and step != config.steps and not stop:
                on_state(loop_state(loop, step, config.steps))
            if stop:
                if bar is not None:
                    bar.write(f"step {step}: {config.patience} validations without a better score since step "
                              f"{result.best_step}: stopped")
                break
    finally:
        if bar is not None:
            bar.close()
    if loop.best_weights is not None:
        loop.model.load_state_dict(loop.best_weights)
    if config.val_stride > 1 and vals:  # the kept weights, scored on every held-out frame
        result.best_by_set = evaluate_sets(loop.model, vals, targets, view)
        result.best = result.best_by_set[next(iter(vals))]
    loop.model.eval().cpu()
    result.wall_s = loop.wall_s()
    return result
