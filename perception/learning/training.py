"""A generic train / evaluate loop for every pick model in ``perception``.

Models implement two methods (see :class:`PickModel`):

    loss(batch: Batch) -> (scalar loss, {name: float})
    predict(images (N,3,H,W) float [0,1], labels (N,) | None) -> PickPrediction

and carry ``config`` (a dataclass) and ``kind`` (a registry name), so that
:func:`save_checkpoint` / :func:`load_checkpoint` can rebuild them.

Datasets are :class:`perception.data.keypoint_data.KeypointDataset` (or anything
yielding :class:`KeypointSample`, stacked once): images uint8 (H, W, 3) RGB,
keypoints (k, 2) pixels, a class label and a per-keypoint visibility mask.
Images are resized once to the model's input size (INTER_AREA); keypoints are
mapped with u_in = (u + 0.5) * W_in / W - 0.5, and predictions are mapped back,
so every metric is in the dataset's own pixel frame (224x224 for the thesis's
datasets) whatever the model's input resolution.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol, Sequence

import cv2
import numpy as np
import torch

from perception.learning.device import model_device, resolve_device
from perception.data.keypoint_data import KeypointDataset, KeypointDatasetLike
from perception.data.metrics import PickMetrics, pick_metrics
from perception.networks.models import MODELS
from perception.networks.sea_net import Batch, PickPrediction


class PickModel(Protocol):
    kind: str
    config: Any

    def loss(self, batch: Batch) -> tuple[torch.Tensor, dict[str, float]]: ...

    def predict(self, images: torch.Tensor, labels: torch.Tensor | None = None) -> PickPrediction: ...


@dataclass(frozen=True)
class TrainConfig:
    """Training hyper-parameters.

    Attributes:
        epochs: passes over the training set (the thesis: 75).
        min_steps: at least this many optimiser steps (more epochs on small sets); 0 = off.
        max_steps: at most this many optimiser steps; 0 = no cap.
        batch_size: images per step.
        lr: Adam learning rate (the thesis: 1e-4).
        cosine: cosine-decay the learning rate to 0 over the run.
        input_hw: (H, W) the model sees, both divisible by 8; None = the dataset's size.
        shift_px: random translation augmentation, up to +-shift_px model-input pixels (0 = off).
        num_threads: torch.set_num_threads value (None = leave as is).
        channels_last: use the channels-last memory format.
        compile: torch.compile the model (slow to start; off by default).
        seed: torch / numpy seed for initialisation and batch order.
        device: where to train (:func:`perception.learning.device.resolve_device`: auto, cpu, cuda); the model stays
            there (:func:`predict_dataset` runs it where it is).
        progress: tqdm progress bars.
        recalibrate_bn: after training, recompute BatchNorm running statistics
            with the final weights (:func:`recalibrate_batchnorm`); no effect on
            a model without BatchNorm (the thesis's hourglass has none).
    """

    epochs: int = 75
    min_steps: int = 0
    max_steps: int = 0
    batch_size: int = 8
    lr: float = 1e-4
    cosine: bool = False
    input_hw: tuple[int, int] | None = None
    shift_px: int = 0
    num_threads: int | None = None
    channels_last: bool = False
    compile: bool = False
    seed: int = 0
    progress: bool = True
    recalibrate_bn: bool = True
    device: str = "cpu"

    def __post_init__(self) -> None:
        if self.epochs < 0:
            raise ValueError(f"epochs must be >= 0, got {self.epochs}")
        if self.min_steps < 0 or self.max_steps < 0:
            raise ValueError(f"min_steps/max_steps must be >= 0, got {self.min_steps}/{self.max_steps}")
        if self.batch_size < 1:
            raise ValueError(f"batch_size must be >= 1, got {self.batch_size}")
        if not self.lr > 0:
            raise ValueError(f"lr must be > 0, got {self.lr}")
        if self.input_hw is not None and (len(self.input_hw) != 2 or any(s <= 0 or s % 8 for s in self.input_hw)):
            raise ValueError(f"input_hw must be two positive multiples of 8, got {self.input_hw}")
        if self.shift_px < 0:
            raise ValueError(f"shift_px must be >= 0, got {self.shift_px}")
        if self.num_threads is not None and self.num_threads < 1:
            raise ValueError(f"num_threads must be >= 1, got {self.num_threads}")


@dataclass
class TrainResult:
    """What :func:`train_model` returns.

    Attributes:
        losses: mean training loss per epoch.
        parts: mean of each named loss part per epoch.
        steps: optimiser steps taken.
        wall_s: training wall time in seconds.
        epochs: epochs run.
    """

    losses: list[float]
    parts: list[dict[str, float]]
    steps: int
    wall_s: float
    epochs: int


def as_keypoint_dataset(data: KeypointDataset | KeypointDatasetLike, keypoint_names: Sequence[str] | None = None
                        ) -> KeypointDataset:
    """Stack a generic dataset into arrays (no-op for a :class:`KeypointDataset`)."""
    if isinstance(data, KeypointDataset):
        return data
    samples = [data[i] for i in range(len(data))]
    k = len(samples[0].keypoints_uv) if samples else 0
    names = tuple(keypoint_names) if keypoint_names is not None else tuple(f"kp{i}" for i in range(k))
    return KeypointDataset.stack(samples, names)


def _scale(src_hw: tuple[int, int], dst_hw: tuple[int, int]) -> tuple[float, float]:
    """(scale_u, scale_v) from src to dst pixel frames."""
    return dst_hw[1] / src_hw[1], dst_hw[0] / src_hw[0]


def map_uv(uv: np.ndarray, scale_uv: tuple[float, float]) -> np.ndarray:
    """u' = (u + 0.5) * s_u - 0.5, v' likewise; (..., 2) -> (..., 2)."""
    s = np.asarray(scale_uv, np.float64)
    return (np.asarray(uv, np.float64) + 0.5) * s - 0.5


def resize_images(images_rgb: np.ndarray, input_hw: tuple[int, int]) -> np.ndarray:
    """(N, H, W, 3) uint8 -> (N, H_in, W_in, 3) uint8 (INTER_AREA when shrinking)."""
    n, h, w, _ = images_rgb.shape
    if (h, w) == tuple(input_hw):
        return images_rgb
    interp = cv2.INTER_AREA if input_hw[0] < h else cv2.INTER_LINEAR
    out = np.empty((n, input_hw[0], input_hw[1], 3), np.uint8)
    for i in range(n):
        out[i] = cv2.resize(images_rgb[i], (input_hw[1], input_hw[0]), interpolation=interp)
    return out


def _to_tensor(images_u8: np.ndarray, channels_last: bool) -> torch.Tensor:
    x = torch.from_numpy(np.ascontiguousarray(images_u8)).permute(0, 3, 1, 2).float().div_(255.0)
    return x.contiguous(memory_format=torch.channels_last) if channels_last else x.contiguous()


def _shift(images: np.ndarray, kps: np.ndarray, rng: np.random.Generator, max_px: int
           ) -> tuple[np.ndarray, np.ndarray]:
    """Random integer translation per image (edge pixels replicated); keypoints move with it."""
    out = np.empty_like(images)
    kps = kps.copy()
    h, w = images.shape[1:3]
    for i in range(len(images)):
        du, dv = rng.integers(-max_px, max_px + 1, size=2)
        m = np.float32([[1, 0, du], [0, 1, dv]])
        out[i] = cv2.warpAffine(images[i], m, (w, h), borderMode=cv2.BORDER_REPLICATE)
        kps[i] += (du, dv)
    return out, kps


def train_model(model: torch.nn.Module, train_set: KeypointDataset | KeypointDatasetLike,
                config: TrainConfig = TrainConfig()) -> TrainResult:
    """Train ``model`` in place with Adam; returns the loss history.

    The number of optimiser steps is epochs * ceil(N / batch_size), raised to
    ``min_steps`` and capped at ``max_steps`` (epochs are rounded up to cover it).
    """
    data = as_keypoint_dataset(train_set)
    if len(data) == 0:
        raise ValueError("train_set is empty")
    if config.num_threads is not None:
        torch.set_num_threads(config.num_threads)
    torch.manual_seed(config.seed)
    rng = np.random.default_rng(config.seed)
    src_hw = data.image_hw
    in_hw = tuple(config.input_hw) if config.input_hw is not None else src_hw
    images = resize_images(data.images_rgb, in_hw)
    kps = map_uv(data.keypoints_uv, _scale(src_hw, in_hw)).astype(np.float32)
    n = len(data)
    per_epoch = math.ceil(n / config.batch_size)
    steps = config.epochs * per_epoch
    steps = max(steps, config.min_steps)
    if config.max_steps:
        steps = min(steps, config.max_steps)
    epochs = math.ceil(steps / per_epoch) if steps else 0
    device = resolve_device(config.device)
    model.to(device)
    if config.channels_last:
        model.to(memory_format=torch.channels_last)
    step_fn = torch.compile(model.loss) if config.compile else model.loss
    groups = model.optimizer_groups(config.lr) if hasattr(model, "optimizer_groups") else model.parameters()
    opt = torch.optim.Adam(groups, lr=config.lr)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, max(1, steps)) if config.cosine else None
    model.train()
    losses: list[float] = []
    parts: list[dict[str, float]] = []
    done = 0
    t0 = time.perf_counter()
    bar = None
    if config.progress:
        from tqdm import tqdm
        bar = tqdm(total=steps, desc=f"train {getattr(model, 'kind', 'model')}", leave=False, dynamic_ncols=True)
    for _ in range(epochs):
        order = rng.permutation(n)
        total, count, acc = 0.0, 0, {}
        for b in range(per_epoch):
            if done >= steps:
                break
            idx = np.sort(order[b * config.batch_size:(b + 1) * config.batch_size])
            im, kp = images[idx], kps[idx]
            if config.shift_px:
                im, kp = _shift(im, kp, rng, config.shift_px)
            batch = Batch(_to_tensor(im, config.channels_last).to(device), torch.from_numpy(kp).to(device),
                          torch.from_numpy(data.labels[idx]).to(device), torch.from_numpy(data.visible[idx]).to(device))
            loss, logs = step_fn(batch)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            if sched is not None:
                sched.step()
            done += 1
            total += float(loss.detach()) * len(idx)
            count += len(idx)
            for key, v in logs.items():
                acc[key] = acc.get(key, 0.0) + v * len(idx)
            if bar is not None:
                bar.update(1)
                bar.set_postfix(loss=f"{float(loss.detach()):.3f}")
        if count:
            losses.append(total / count)
            parts.append({key: v / count for key, v in acc.items()})
    if bar is not None:
        bar.close()
    if config.recalibrate_bn:
        recalibrate_batchnorm(model, images, channels_last=config.channels_last)
    model.eval()
    return TrainResult(losses, parts, done, time.perf_counter() - t0, len(losses))


@torch.no_grad()
def recalibrate_batchnorm(model: torch.nn.Module, images_u8: np.ndarray, batch_size: int = 32,
                          channels_last: bool = False) -> int:
    """Recompute every BatchNorm layer's running statistics with the final weights.

    During training the running mean/variance are an exponential average over
    batches seen while the weights were still changing; evaluated with them,
    a head whose input features drifted late in training can be far off (seen
    here as a class head at chance on the test set although it fit the training
    set). One pass over the training images in train mode, with a cumulative
    average (``momentum=None``) and no gradients, replaces them by the
    statistics of the trained network. Returns the number of layers reset.
    """
    norms = [m for m in model.modules() if isinstance(m, torch.nn.modules.batchnorm._BatchNorm)]
    if not norms:
        return 0
    momenta = [m.momentum for m in norms]
    for m in norms:
        m.reset_running_stats()
        m.momentum = None
    model.train()
    for b in range(0, len(images_u8), batch_size):
        chunk = images_u8[b:b + batch_size]
        if len(chunk) > 1:  # a batch of one has no batch statistics
            model(_to_tensor(chunk, channels_last).to(model_device(model)))
    for m, momentum in zip(norms, momenta):
        m.momentum = momentum
    model.eval()
    return len(norms)


@torch.no_grad()
def predict_dataset(model: torch.nn.Module, data: KeypointDataset | KeypointDatasetLike,
                    input_hw: tuple[int, int] | None = None, batch_size: int = 32,
                    channels_last: bool = False) -> PickPrediction:
    """Run ``model.predict`` over a dataset; pixels come back in the dataset's frame.

    Labels are passed to ``predict`` (only models with no classification head
    that are told to read the labelled channel use them).
    """
    data = as_keypoint_dataset(data)
    src_hw = data.image_hw
    in_hw = tuple(input_hw) if input_hw is not None else src_hw
    images = resize_images(data.images_rgb, in_hw)
    model.eval()
    outs: list[PickPrediction] = []
    for b in range(0, len(data), batch_size):
        x = _to_tensor(images[b:b + batch_size], channels_last).to(model_device(model))
        outs.append(model.predict(x, torch.from_numpy(data.labels[b:b + batch_size]).to(x.device)))
    cat = lambda name: torch.cat([getattr(o, name).cpu() for o in outs])  # noqa: E731
    pred = PickPrediction(cat("pick_uv"), cat("chosen"), cat("confidence"), cat("class_probs"), cat("channel_uv"))
    su, sv = _scale(in_hw, src_hw)
    return pred.rescaled(su, sv)


def evaluate(model: torch.nn.Module, data: KeypointDataset | KeypointDatasetLike,
             input_hw: tuple[int, int] | None = None, batch_size: int = 32) -> tuple[PickMetrics, PickPrediction]:
    """Thesis metrics of ``model`` on ``data`` (dataset pixel frame)."""
    data = as_keypoint_dataset(data)
    pred = predict_dataset(model, data, input_hw, batch_size)
    chosen = pred.chosen.numpy()
    has_head = bool((chosen >= 0).all()) and torch.isfinite(pred.class_probs).all()
    metrics = pick_metrics(pred.pick_uv.numpy(), data.target_uv, chosen if has_head else None, data.labels,
                           pred.channel_uv.numpy(), data.keypoints_uv, data.visible)
    return metrics, pred


def model_registry() -> dict[str, tuple[type, type]]:
    """kind -> (model class, config class) for every pick model (the rows of :data:`perception.networks.models.MODELS`)."""
    return {kind: spec.classes() for kind, spec in MODELS.items()}


def build_model(kind: str, config: dict | Any) -> torch.nn.Module:
    """Build a model by registry name from a config dataclass or its ``asdict``."""
    reg = model_registry()
    if kind not in reg:
        raise ValueError(f"unknown model kind {kind!r}; known: {sorted(reg)}")
    model_cls, cfg_cls = reg[kind]
    if isinstance(config, dict):
        fields = {f.name for f in dataclasses.fields(cfg_cls)}
        config = cfg_cls(**{k: v for k, v in config.items() if k in fields})
    return model_cls(config)


def save_checkpoint(path: Path, model: torch.nn.Module, meta: dict | None = None) -> Path:
    """Write {kind, config, state_dict, meta} with torch.save (via a temp file, then rename)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + ".tmp")
    torch.save({"format": "hsim-pick-model-1", "kind": model.kind, "config": dataclasses.asdict(model.config),
                "state_dict": model.state_dict(), "meta": dict(meta or {})}, tmp)
    tmp.replace(path)
    return path


def _check_archive(path: Path) -> None:
    """Raise ValueError unless ``path`` is an intact zip archive (what torch.save writes), every member's
    CRC-32 checked: torch's own reader can crash the process on a damaged archive, or load flipped weights."""
    import struct
    import zipfile
    import zlib

    try:
        with zipfile.ZipFile(path) as archive:
            bad = archive.testzip()
    except (zipfile.BadZipFile, zlib.error, struct.error, OSError, ValueError, EOFError, NotImplementedError,
            RuntimeError, OverflowError) as exc:
        raise ValueError(f"cannot read checkpoint {path}: not a torch checkpoint, or a damaged one "
                         f"({type(exc).__name__}: {' '.join(str(exc).split())[:120]})") from None
    if bad is not None:
        raise ValueError(f"cannot read checkpoint {path}: damaged (the CRC of its member {bad!r} does not match)")


def load_checkpoint(path: Path) -> tuple[torch.nn.Module, dict]:
    """Read a checkpoint written by :func:`save_checkpoint`; returns (model in eval mode, meta).

    Raises ValueError when the file is not such a checkpoint.
    """
    _check_archive(Path(path))
    try:
        blob = torch.load(Path(path), map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001 - any unreadable file
        detail = " ".join(str(exc).split())[:160]
        raise ValueError(f"cannot read checkpoint {path}: not a torch checkpoint, or a damaged one "
                         f"({type(exc).__name__}: {detail})") from None
    if not isinstance(blob, dict) or blob.get("format") != "hsim-pick-model-1":
        raise ValueError(f"{path} is not an hsim pick-model checkpoint")
    try:
        cfg = dict(blob["config"])
        for key in ("input_hw",):
            if isinstance(cfg.get(key), list):
                cfg[key] = tuple(cfg[key])
        model = build_model(blob["kind"], cfg)
        model.load_state_dict(blob["state_dict"])
        meta = dict(blob.get("meta", {}))
    except KeyError as exc:
        raise ValueError(f"{path} is an incomplete checkpoint: it lacks {exc}") from None
    except (RuntimeError, TypeError, ValueError, AttributeError) as exc:  # load_state_dict: missing keys, shapes
        detail = " ".join(str(exc).split())
        raise ValueError(f"{path}: the weights do not fit the model they name "
                         f"({type(exc).__name__}: {detail[:200]})") from None
    model.eval()
    return model, meta
