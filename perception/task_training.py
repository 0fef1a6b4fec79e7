"""Training SEA Net on a robot task's self-labelled demonstrations.

The thesis's SEA Net has one output channel per keypoint and a
classification head that says which sub-task comes next. Here the channels
are the task's keypoints (nut handle, nut centre, peg top, ...) and the
classes are the task's sub-tasks plus "done"; the head keeps one output per
channel (as :class:`~perception.sea_net.SeaNet` builds it) and classes index
its first ``S + 1`` outputs, so ``S + 1 <= K`` is required.

The closed-loop baseline, the Transporter pick net (``model="transporter"``),
trains on the same frames without a class head: its channels are *roles*
(:func:`role_targets`): the pick point and the nut centre on pick frames,
the place point on place frames; done frames have no role and teach it
nothing.

Everything here is torch and numpy on a :class:`KeypointDataset`; the
simulator never appears.
"""

from __future__ import annotations

import copy
import math
import time
from dataclasses import dataclass, field

import numpy as np
import torch
import torch.nn.functional as F

from perception.keypoint_data import KeypointDataset
from perception.metrics import SIGMA_LENIENT_PX, SIGMA_STRICT_PX, keypoint_similarity
from perception.sea_net import Batch, SeaNet, SeaNetConfig, argmax_uv
from perception.training import _to_tensor

GAMMA = 0.5
TASK_MODELS = ("sea_net", "transporter")


@dataclass(frozen=True)
class TaskTrainConfig:
    """Hyper-parameters of SEA Net training on demonstrations.

    Attributes:
        width: hourglass width multiplier (0.25: 16..128 filters, sized for two CPU cores).
        epochs: most passes over the training frames.
        patience: stop after this many epochs without a better validation score.
        batch_size / lr: Adam settings.
        target_sigma_px: Gaussian pixel targets (None: the thesis's one-hot).
        subpixel_radius: soft-argmax read-out window (None: integer argmax, the thesis's).
        class_weight: lambda of eq. 5.3 (1 in the thesis). Six keypoint
            cross-entropies of ~log(H W) each dwarf one class cross-entropy of
            ~log(S + 1), so the shared features learn the class slowly at 1.
        head_norm / head_lr_scale: batch-normalised pooled features and a larger
            learning rate for the classification head (see SeaNetConfig); off / 1
            in the thesis.
        head_attend: the class head also reads decoder features under each
            keypoint's heatmap (see SeaNetConfig); off in the thesis.
        model: "sea_net", or "transporter" for the closed-loop baseline (role
            channels, no class head; the class settings are then unused).
        num_threads: torch threads.
        seed: initialisation and batch order.
        progress: tqdm bars.
    """

    width: float = 0.25
    epochs: int = 6
    patience: int = 3
    batch_size: int = 16
    lr: float = 1e-3
    target_sigma_px: float | None = 1.0
    subpixel_radius: int | None = 2
    head_norm: bool = True
    head_lr_scale: float = 10.0
    class_weight: float = 10.0
    head_attend: bool = True
    model: str = field(default="sea_net", metadata={"choices": TASK_MODELS})
    num_threads: int | None = field(default=None, metadata={"flag": "--threads"})
    seed: int = 0
    progress: bool = field(default=True, metadata={"cli": False})

    def __post_init__(self) -> None:
        if not self.width > 0:
            raise ValueError(f"width must be > 0, got {self.width}")
        if self.epochs < 1 or self.patience < 1 or self.batch_size < 1:
            raise ValueError(f"epochs, patience and batch_size must be >= 1, got {self.epochs}, {self.patience}, {self.batch_size}")
        if not self.lr > 0:
            raise ValueError(f"lr must be > 0, got {self.lr}")
        if self.model not in TASK_MODELS:
            raise ValueError(f"model must be one of {TASK_MODELS}, got {self.model!r}")


@dataclass
class TaskMetrics:
    """Offline accuracy on demonstration frames (the thesis's Table 6.2 protocol).

    Attributes:
        overall_strict / overall_lenient: frames whose class is right and, for a
            sub-task, every keypoint it uses lies within the OKS threshold
            (sigma 2 px / 20 px, gamma 0.5); evaluated on frames where those
            keypoints are visible.
        classification: class accuracy over all frames.
        per_head_strict: OKS accuracy (sigma 2 px) of each keypoint channel on
            the frames where it is visible.
        median_error_px: median pixel error of each channel (visible frames).
        frames: frames evaluated.
    """

    overall_strict: float
    overall_lenient: float
    classification: float
    per_head_strict: list[float]
    median_error_px: list[float]
    frames: int

    def as_dict(self) -> dict:
        return {k: v for k, v in self.__dict__.items()}


def build_task_model(num_keypoints: int, config: TaskTrainConfig) -> torch.nn.Module:
    if config.model == "transporter":
        from perception.baselines import TRANSPORTER_NUM_ROLES, TransporterConfig, TransporterPickNet

        return TransporterPickNet(TransporterConfig(num_keypoints=num_keypoints, channels=TRANSPORTER_NUM_ROLES,
                                                    width=config.width, target_sigma_px=config.target_sigma_px,
                                                    subpixel_radius=config.subpixel_radius))
    return SeaNet(SeaNetConfig(num_keypoints=num_keypoints, width=config.width,
                               target_sigma_px=config.target_sigma_px, subpixel_radius=config.subpixel_radius,
                               head_norm=config.head_norm, head_lr_scale=config.head_lr_scale,
                               lam=config.class_weight, head_attend=config.head_attend))


@torch.no_grad()
def predict_frames(model: SeaNet, images_rgb: np.ndarray, num_classes: int, batch_size: int = 32
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Returns class probabilities (N, C), every channel's pixel (N, K, 2), and its window mass (N, K)."""
    model.eval()
    probs, uvs, masses = [], [], []
    for b in range(0, len(images_rgb), batch_size):
        logits, class_logits = model(_to_tensor(images_rgb[b:b + batch_size], False))
        uv, mass = argmax_uv(logits, model.config.subpixel_radius)
        probs.append(F.softmax(class_logits[:, :num_classes].float(), -1).numpy())
        uvs.append(uv.numpy())
        masses.append(mass.numpy())
    return np.concatenate(probs), np.concatenate(uvs), np.concatenate(masses)


def role_keypoints(labels: np.ndarray, subtask_keypoints: list[list[int]], subtask_roles: list[list[int]],
                   num_roles: int) -> np.ndarray:
    """(N, num_roles) the keypoint each role stands for on each frame, -1 where the frame's sub-task has no such role."""
    kp = np.full((len(labels), num_roles), -1)
    for c, (kps, roles) in enumerate(zip(subtask_keypoints, subtask_roles, strict=True)):
        rows = np.flatnonzero(labels == c)
        for k, r in zip(kps, roles, strict=True):
            kp[rows, r] = k
    return kp


def role_targets(labels: np.ndarray, keypoints_uv: np.ndarray, visible: np.ndarray,
                 subtask_keypoints: list[list[int]], subtask_roles: list[list[int]], num_roles: int
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Role targets of a headless pick net: on a frame of sub-task c, role
    ``subtask_roles[c][j]`` is keypoint ``subtask_keypoints[c][j]``.

    Args:
        labels: (N,) class per frame; ``len(subtask_keypoints)`` is done.
        keypoints_uv: (N, K, 2) pixels of every keypoint; visible: (N, K) bool.
        subtask_keypoints: keypoint indices each sub-task uses.
        subtask_roles: the role channel of each of those keypoints.
        num_roles: channels of the net.

    Returns:
        role_uv (N, num_roles, 2) float32 (0 where there is no role) and
        role_visible (N, num_roles) bool: False for done frames, for roles the
        active sub-task does not use and for invisible keypoints.
    """
    kp = role_keypoints(labels, subtask_keypoints, subtask_roles, num_roles)
    has = kp >= 0
    idx = np.where(has, kp, 0)
    uv = np.take_along_axis(keypoints_uv, idx[..., None], 1).astype(np.float32) * has[..., None]
    vis = np.take_along_axis(visible, idx, 1) & has
    return uv, vis


@torch.no_grad()
def predict_roles(model: torch.nn.Module, images_rgb: np.ndarray, batch_size: int = 32
                  ) -> tuple[np.ndarray, np.ndarray]:
    """A headless pick net's role pixels (N, R, 2) and their window mass (N, R)."""
    model.eval()
    uvs, masses = [], []
    for b in range(0, len(images_rgb), batch_size):
        uv, mass = argmax_uv(model(_to_tensor(images_rgb[b:b + batch_size], False)), model.config.subpixel_radius)
        uvs.append(uv.numpy())
        masses.append(mass.numpy())
    return np.concatenate(uvs), np.concatenate(masses)


def role_metrics(role_uv: np.ndarray, data: KeypointDataset, subtask_keypoints: list[list[int]],
                 subtask_roles: list[list[int]]) -> TaskMetrics:
    """The thesis's metrics for a headless net whose sub-task comes from the task's order.

    A frame's roles are scored against the keypoints of its labelled sub-task
    (in the loop the order supplies that sub-task), so overall accuracy asks
    that every keypoint of the active sub-task lies within the threshold, on
    frames where they are visible. Done frames are not counted (the net says
    nothing there) and classification is NaN (it has no class head). A
    keypoint's per-head figures count the frames where it is active.
    """
    k = data.keypoints_uv.shape[1]
    roles = role_uv.shape[1]
    target_uv, target_vis = role_targets(data.labels, data.keypoints_uv, data.visible, subtask_keypoints,
                                         subtask_roles, roles)
    keypoint_of = role_keypoints(data.labels, subtask_keypoints, subtask_roles, roles)
    exists = keypoint_of >= 0
    counted = exists.any(1) & (target_vis | ~exists).all(1)
    ks_s = keypoint_similarity(role_uv, target_uv, SIGMA_STRICT_PX)
    ks_l = keypoint_similarity(role_uv, target_uv, SIGMA_LENIENT_PX)
    ok_s = ((ks_s > GAMMA) | ~exists).all(1)[counted]
    ok_l = ((ks_l > GAMMA) | ~exists).all(1)[counted]
    err = np.linalg.norm(role_uv - target_uv, axis=-1)
    heads, med = [], []
    for kp in range(k):
        m = (keypoint_of == kp) & target_vis
        heads.append(float((ks_s[m] > GAMMA).mean()) if m.any() else float("nan"))
        med.append(float(np.median(err[m])) if m.any() else float("nan"))
    return TaskMetrics(overall_strict=float(ok_s.mean()) if counted.any() else float("nan"),
                       overall_lenient=float(ok_l.mean()) if counted.any() else float("nan"),
                       classification=float("nan"), per_head_strict=heads, median_error_px=med,
                       frames=int(counted.sum()))


def task_metrics(class_probs: np.ndarray, channel_uv: np.ndarray, data: KeypointDataset,
                 subtask_keypoints: list[list[int]]) -> TaskMetrics:
    """The thesis's metrics for a task with sub-tasks ``subtask_keypoints`` (keypoint indices each uses)."""
    pred = class_probs.argmax(1)
    labels = data.labels
    done = len(subtask_keypoints)
    ks_s = keypoint_similarity(channel_uv, data.keypoints_uv, SIGMA_STRICT_PX)  # (N, K)
    ks_l = keypoint_similarity(channel_uv, data.keypoints_uv, SIGMA_LENIENT_PX)
    ok_s, ok_l, counted = [], [], []
    for i, c in enumerate(labels):
        if c == done:
            counted.append(True)
            ok_s.append(pred[i] == done)
            ok_l.append(pred[i] == done)
            continue
        kps = subtask_keypoints[c]
        if not data.visible[i, kps].all():
            counted.append(False)
            continue
        counted.append(True)
        ok_s.append(pred[i] == c and bool((ks_s[i, kps] > GAMMA).all()))
        ok_l.append(pred[i] == c and bool((ks_l[i, kps] > GAMMA).all()))
    heads, med = [], []
    for j in range(data.keypoints_uv.shape[1]):
        m = data.visible[:, j]
        heads.append(float((ks_s[m, j] > GAMMA).mean()) if m.any() else float("nan"))
        err = np.linalg.norm(channel_uv[m, j] - data.keypoints_uv[m, j], axis=-1)
        med.append(float(np.median(err)) if m.any() else float("nan"))
    return TaskMetrics(overall_strict=float(np.mean(ok_s)), overall_lenient=float(np.mean(ok_l)),
                       classification=float((pred == labels).mean()), per_head_strict=heads,
                       median_error_px=med, frames=int(sum(counted)))


@dataclass
class TaskTrainResult:
    model: torch.nn.Module
    history: list[dict] = field(default_factory=list)
    best_epoch: int = 0
    best: TaskMetrics | None = None
    wall_s: float = 0.0
    stopped_early: bool = False


def train_on_task(train: KeypointDataset, val: KeypointDataset, subtask_keypoints: list[list[int]],
                  config: TaskTrainConfig = TaskTrainConfig(),
                  subtask_roles: list[list[int]] | None = None) -> TaskTrainResult:
    """Train with per-epoch validation and early stopping on the strict overall accuracy.

    SEA Net trains on every frame; the Transporter baseline on the frames
    that have a role (:func:`role_targets`; ``subtask_roles`` is then required).
    """
    num_classes = len(subtask_keypoints) + 1
    k = train.keypoints_uv.shape[1]
    headless = config.model == "transporter"
    if num_classes > k and not headless:
        raise ValueError(f"{num_classes} classes need at least as many keypoint channels, got {k}")
    if headless and subtask_roles is None:
        raise ValueError("the Transporter baseline needs subtask_roles (the role channel of each keypoint)")
    if config.num_threads is not None:
        torch.set_num_threads(config.num_threads)
    torch.manual_seed(config.seed)
    rng = np.random.default_rng(config.seed)
    model = build_task_model(k, config)
    if headless:
        opt = torch.optim.Adam(model.parameters(), lr=config.lr)
        role_uv, role_vis = role_targets(train.labels, train.keypoints_uv, train.visible, subtask_keypoints,
                                         subtask_roles, model.config.channels)
        frames = np.flatnonzero(role_vis.any(1))
    else:
        opt = torch.optim.Adam(model.optimizer_groups(config.lr))
        frames = np.arange(len(train))
    per_epoch = math.ceil(len(frames) / config.batch_size)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, per_epoch * config.epochs)
    result = TaskTrainResult(model=model)
    best_score, best_state, since_best = -1.0, None, 0
    t0 = time.perf_counter()
    bar = None
    if config.progress:
        from tqdm import tqdm

        bar = tqdm(total=per_epoch * config.epochs, desc="train " + ("Transporter" if headless else "SEA Net"),
                   unit="step", dynamic_ncols=True)
    kps_all = train.keypoints_uv.astype(np.float32)
    for epoch in range(config.epochs):
        model.train()
        order = frames[rng.permutation(len(frames))]
        total = 0.0
        for b in range(per_epoch):
            idx = np.sort(order[b * config.batch_size:(b + 1) * config.batch_size])
            images = _to_tensor(train.images_rgb[idx], False)
            if headless:
                loss = model.role_loss(images, torch.from_numpy(role_uv[idx]), torch.from_numpy(role_vis[idx]))
            else:
                batch = Batch(images, torch.from_numpy(kps_all[idx]), torch.from_numpy(train.labels[idx]),
                              torch.from_numpy(train.visible[idx]))
                loss, _parts = model.loss(batch)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            sched.step()
            total += float(loss.detach()) * len(idx)
            if bar is not None:
                bar.update(1)
                bar.set_postfix(epoch=epoch + 1, loss=f"{float(loss.detach()):.3f}")
        if headless:
            m = role_metrics(predict_roles(model, val.images_rgb)[0], val, subtask_keypoints, subtask_roles)
        else:
            probs, uv, _mass = predict_frames(model, val.images_rgb, num_classes)
            m = task_metrics(probs, uv, val, subtask_keypoints)
        result.history.append({"epoch": epoch + 1, "train_loss": total / len(frames), **m.as_dict()})
        if bar is not None:
            bar.write(f"epoch {epoch + 1}: loss {total / len(frames):.3f}  val overall@2px {100 * m.overall_strict:.1f}%"
                      + ("" if headless else f"  class {100 * m.classification:.1f}%"))
        if m.overall_strict > best_score:
            best_score, best_state, since_best = m.overall_strict, copy.deepcopy(model.state_dict()), 0
            result.best_epoch, result.best = epoch + 1, m
        else:
            since_best += 1
            if since_best >= config.patience:
                result.stopped_early = True
                break
    if bar is not None:
        bar.close()
    if best_state is not None:
        model.load_state_dict(best_state)
    model.eval()
    result.wall_s = time.perf_counter() - t0
    return result
