"""The loop of :func:`~perception.learning.task_training.train_on_task`: its state, one optimiser step, one validation.

:class:`TrainLoop` holds everything the loop changes as it runs (the model, its
optimiser and schedule, numpy's generator, the batch order still pending, the
running training loss, the best weights so far and the result being filled);
:func:`start_loop` builds it from a seed, :func:`restore_loop` puts a stopped
training's :class:`~perception.learning.train_state.TrainState` back into it and
:func:`loop_state` takes one out. A training is, in order::

    targets = task_targets(train, vals, subtask_keypoints, config, subtask_roles)
    loop = start_loop(train, config, targets)   # (restore_loop(loop, resume, config))
    loss = train_step(loop, train, config, view, targets)        # every step
    metrics = validate(loop, step, sets, targets, view)          # every eval_every steps
    stop_now(loop, config, metrics)

Every function draws its random numbers (torch's and numpy's) in the order the
loop always did, so a training with the same seed gives bit-identical weights.
"""

from __future__ import annotations

import copy
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch

from perception.learning.device import resolve_device
from perception.data.keypoint_data import KeypointDataset
from perception.networks.models import model_spec
from perception.networks.sea_net import Batch
from perception.learning.task_train_config import TaskTrainConfig
from perception.learning.task_supervision import (TaskMetrics, TaskTrainResult, _evaluate, augment_batch, build_task_model,
                                      role_targets)
from perception.learning.train_state import TrainState
from perception.learning.training import _to_tensor
from perception.geometry.views import ViewSpec


@dataclass(frozen=True)
class TaskTargets:
    """What a network is taught on a task's frames.

    Attributes:
        subtask_keypoints: the keypoint indices each sub-task uses.
        subtask_roles: a headless net's (the Transporter baseline's) role channel of each of those
            keypoints (see :func:`~perception.learning.task_training.role_targets`); None for a net with a class head.
        uses_gripper: the class head also reads each frame's gripper opening.
    """

    subtask_keypoints: list[list[int]]
    subtask_roles: list[list[int]] | None = None
    uses_gripper: bool = False

    @property
    def headless(self) -> bool:
        """Whether the net has no class head (it learns role channels, the task's order picks the sub-task)."""
        return self.subtask_roles is not None


def task_targets(train: KeypointDataset, vals: dict[str, KeypointDataset], subtask_keypoints: list[list[int]],
                 config: TaskTrainConfig, subtask_roles: list[list[int]] | None) -> TaskTargets:
    """What ``config.model`` learns from these sets, once they are checked to fit it (ValueError where not).

    A class head needs a keypoint channel per class (the sub-tasks and done), a headless net
    ``subtask_roles``; the images must have the config's view channels, and a class head that reads
    the gripper a gripper opening on every frame.
    """
    num_classes = len(subtask_keypoints) + 1
    k = train.keypoints_uv.shape[1]
    headless = not model_spec(config.model).class_head
    if num_classes > k and not headless:
        raise ValueError(f"{num_classes} classes need at least as many keypoint channels, got {k}")
    if headless and subtask_roles is None:
        raise ValueError("the Transporter baseline needs subtask_roles (the role channel of each keypoint)")
    if train.images_rgb.shape[-1] != config.in_channels:
        raise ValueError(f"the images have {train.images_rgb.shape[-1]} channels, the config's view "
                         f"{config.channels} has {config.in_channels}")
    uses_gripper = config.gripper_input and not headless
    if uses_gripper and any(d.gripper_opening is None for d in (train, *vals.values())):
        raise ValueError("gripper_input: every frame must carry the gripper's opening (robot demonstrations do; "
                         "synthetic data does not)")
    return TaskTargets(subtask_keypoints, subtask_roles if headless else None, uses_gripper)


@dataclass
class TrainLoop:
    """The training loop's state between two steps.

    Attributes:
        model / opt / sched: the network (on ``device``), its Adam optimiser and cosine schedule.
        rng: numpy's generator: the batch order and the augmentations.
        frames: (F,) int64 the training frames batches are drawn from.
        device: where the network trains.
        result: the result being filled (history, best step and metrics, resumed and stopped steps).
        order: (M,) int64 frames drawn for the coming batches but not yet used.
        loss_total / loss_seen: the training-loss sum and sample count since the last validation.
        best_score: the kept weights' score (-1 before any); best_weights: their state_dict, or None.
        first_step: the step the loop starts at (1, or a resumed state's step + 1).
        wall_before_s: training seconds spent before this call (a resumed training's); started_s: this
            call's ``time.perf_counter()`` at the first step.
    """

    model: torch.nn.Module
    opt: torch.optim.Optimizer
    sched: torch.optim.lr_scheduler.LRScheduler
    rng: np.random.Generator
    frames: np.ndarray
    device: torch.device
    result: TaskTrainResult
    order: np.ndarray = field(default_factory=lambda: np.empty(0, np.int64))
    loss_total: float = 0.0
    loss_seen: int = 0
    best_score: float = -1.0
    best_weights: dict | None = None
    first_step: int = 1
    wall_before_s: float = 0.0
    started_s: float = 0.0

    def wall_s(self) -> float:
        """Training wall time so far, seconds (a resumed training's includes the time before its stop)."""
        return self.wall_before_s + time.perf_counter() - self.started_s


def start_loop(train: KeypointDataset, config: TaskTrainConfig, targets: TaskTargets) -> TrainLoop:
    """A fresh loop: seeds torch and numpy with ``config.seed``, builds the model, optimiser and schedule.

    A headless net trains on the frames that have a role (:func:`~perception.learning.task_training.role_targets`),
    a net with a class head on every frame. Raises ValueError when no frame has a target.
    """
    if config.num_threads is not None:
        torch.set_num_threads(config.num_threads)
    torch.manual_seed(config.seed)
    rng = np.random.default_rng(config.seed)
    device = resolve_device(config.device)
    model = build_task_model(train.keypoints_uv.shape[1], config).to(device)
    if targets.headless:
        opt = torch.optim.Adam(model.parameters(), lr=config.lr)
        frames = np.flatnonzero(role_targets(train.labels, train.keypoints_uv, train.visible,
                                             targets.subtask_keypoints, targets.subtask_roles,
                                             model.config.channels)[1].any(1))
    else:
        opt = torch.optim.Adam(model.optimizer_groups(config.lr))
        frames = np.arange(len(train))
    if len(frames) == 0:
        raise ValueError("no training frame has a target")
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, config.steps)
    return TrainLoop(model=model, opt=opt, sched=sched, rng=rng, frames=frames, device=device,
                     result=TaskTrainResult(model=model))


def restore_loop(loop: TrainLoop, resume: TrainState, config: TaskTrainConfig) -> None:
    """Put a stopped training's state back into ``loop``, to go on from its step to the same end.

    Raises ValueError when the state is of another number of steps, or of no step this training goes on from.
    """
    if not 1 <= resume.step < config.steps or resume.steps != config.steps:
        raise ValueError(f"the training state is of step {resume.step} of {resume.steps}, this training has "
                         f"{config.steps} steps")
    loop.model.load_state_dict(resume.model)
    loop.opt.load_state_dict(resume.optimizer)
    loop.sched.load_state_dict(resume.scheduler)
    torch.set_rng_state(resume.torch_rng)
    loop.rng.bit_generator.state = resume.numpy_rng
    loop.order = np.asarray(resume.order, np.int64)
    loop.loss_total, loop.loss_seen = resume.loss_total, resume.loss_seen
    loop.best_score, loop.best_weights = resume.best_score, resume.best_weights
    result = loop.result
    result.history = [dict(h) for h in resume.history]
    result.best_step = resume.best_step
    result.best = None if resume.best is None else TaskMetrics(**resume.best)
    result.best_by_set = {name: TaskMetrics(**m) for name, m in resume.best_by_set.items()}
    result.resumed_from_step = resume.step
    loop.first_step, loop.wall_before_s = resume.step + 1, resume.wall_s


def loop_state(loop: TrainLoop, step: int, steps: int) -> TrainState:
    """The loop right after the validation of ``step`` (of ``steps``), as a resumable state (copies)."""
    result = loop.result
    return TrainState(
        step=step, steps=steps, model=copy.deepcopy(loop.model.state_dict()),
        optimizer=copy.deepcopy(loop.opt.state_dict()), scheduler=copy.deepcopy(loop.sched.state_dict()),
        torch_rng=torch.get_rng_state(), numpy_rng=copy.deepcopy(loop.rng.bit_generator.state),
        order=loop.order.copy(), loss_total=loop.loss_total, loss_seen=loop.loss_seen, best_score=loop.best_score,
        best_weights=copy.deepcopy(loop.best_weights), best_step=result.best_step,
        best=None if result.best is None else result.best.as_dict(),
        best_by_set={name: m.as_dict() for name, m in result.best_by_set.items()},
        history=copy.deepcopy(result.history), wall_s=loop.wall_s())


def next_batch(loop: TrainLoop, batch_size: int) -> np.ndarray:
    """The next batch's training frames, sorted; the pending order is topped up with a permutation of the
    frames when it holds fewer than ``batch_size``."""
    if len(loop.order) < batch_size:
        loop.order = np.concatenate([loop.order, loop.frames[loop.rng.permutation(len(loop.frames))]])
    idx, loop.order = np.sort(loop.order[:batch_size]), loop.order[batch_size:]
    return idx


def batch_loss(loop: TrainLoop, train: KeypointDataset, idx: np.ndarray, images: np.ndarray, kps: np.ndarray,
               vis: np.ndarray, targets: TaskTargets) -> torch.Tensor:
    """The training loss of the (augmented) batch of frames ``idx``: a headless net's role loss, or SEA Net's.

    ``images`` (B, H, W, C) uint8, ``kps`` (B, K, 2) pixels and ``vis`` (B, K) bool are the batch after augmentation.
    """
    model, device = loop.model, loop.device
    model.train()
    x = _to_tensor(images, False).to(device)
    if targets.headless:
        role_uv, role_vis = role_targets(train.labels[idx], kps, vis, targets.subtask_keypoints, targets.subtask_roles,
                                         model.config.channels)
        return model.role_loss(x, torch.from_numpy(role_uv).to(device), torch.from_numpy(role_vis).to(device))
    grip = (torch.from_numpy(train.gripper_opening[idx].astype(np.float32)).to(device) if targets.uses_gripper
            else None)
    batch = Batch(x, torch.from_numpy(kps.astype(np.float32)).to(device),
                  torch.from_numpy(train.labels[idx]).to(device), torch.from_numpy(vis).to(device), grip)
    loss, _parts = model.loss(batch)
    return loss


def train_step(loop: TrainLoop, train: KeypointDataset, config: TaskTrainConfig, view: ViewSpec,
               targets: TaskTargets) -> torch.Tensor:
    """One optimiser step on the next batch (augmented when ``config.augment``); returns its loss."""
    idx = next_batch(loop, config.batch_size)
    images, kps, vis = train.images_rgb[idx], train.keypoints_uv[idx], train.visible[idx]
    if config.augment:
        images, kps, vis = augment_batch(images, kps, vis, loop.rng, view, config.max_shift_px,
                                         config.max_rotation_deg)
    loss = batch_loss(loop, train, idx, images, kps, vis, targets)
    loop.opt.zero_grad(set_to_none=True)
    loss.backward()
    loop.opt.step()
    loop.sched.step()
    loop.loss_total += float(loss.detach()) * len(idx)
    loop.loss_seen += len(idx)
    return loss


def evaluate_sets(model: torch.nn.Module, sets: dict[str, KeypointDataset], targets: TaskTargets,
                  view: ViewSpec) -> dict[str, TaskMetrics]:
    """The thesis's metrics of ``model`` on each validation set, by name (in the camera's pixels)."""
    return {name: _evaluate(model, v, targets.subtask_keypoints, targets.subtask_roles, view)
            for name, v in sets.items()}


def validate(loop: TrainLoop, step: int, sets: dict[str, KeypointDataset], targets: TaskTargets,
             view: ViewSpec) -> dict[str, TaskMetrics]:
    """The validation of ``step``: score the sets, add a history entry, keep the weights if they are the best.

    The score is the mean strict overall accuracy over the sets; with no set the weights of every
    validation are kept (the last ones win). Resets the running training loss. Returns the metrics by set.
    """
    result = loop.result
    metrics = evaluate_sets(loop.model, sets, targets, view)
    score = float(np.mean([m.overall_strict for m in metrics.values()])) if metrics else float("nan")
    entry: dict = {"step": step, "train_loss": loop.loss_total / max(loop.loss_seen, 1), "score": score}
    for name, m in metrics.items():
        entry.update({f"{name}_{key}" if len(sets) > 1 else key: v for key, v in m.as_dict().items()})
    result.history.append(entry)
    loop.loss_total, loop.loss_seen = 0.0, 0
    if not metrics:  # nothing held out: the weights after the last step are kept
        result.best_step = step
    elif score > loop.best_score:
        loop.best_score, loop.best_weights = score, copy.deepcopy(loop.model.state_dict())
        result.best_step, result.best = step, metrics[next(iter(sets))]
        result.best_by_set = metrics
    return metrics


def stop_now(loop: TrainLoop, config: TaskTrainConfig, metrics: dict[str, TaskMetrics]) -> bool:
    """Whether ``config.patience`` validations in a row have not beaten the best score (never without sets)."""
    result = loop.result
    return (config.patience > 0 and bool(metrics)
            and sum(h["step"] > result.best_step for h in result.history) >= config.patience)


def progress_bar(config: TaskTrainConfig, first_step: int) -> Any:
    """A tqdm bar over the steps, from ``first_step``; None without ``config.progress``."""
    if not config.progress:
        return None
    from tqdm import tqdm

    return tqdm(total=config.steps, initial=first_step - 1, desc="train " + model_spec(config.model).title,
                unit="step", dynamic_ncols=True)


def validation_line(entry: dict, metrics: dict[str, TaskMetrics], targets: TaskTargets) -> str:
    """The progress bar's line after a validation: its history ``entry``'s step and loss, each set's accuracy."""
    return f"step {entry['step']}: loss {entry['train_loss']:.3f}  " + "  ".join(
        f"{name} overall@2px {100 * m.overall_strict:.1f}%"
        + ("" if targets.headless else f" class {100 * m.classification:.1f}%") for name, m in metrics.items())
