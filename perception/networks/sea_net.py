"""SEA Net: the multi-output pick network plus a classification head (thesis ch. 3 and 5).

The hourglass (:mod:`perception.networks.backbone`) gives k logit maps, one image-wide
softmax each (the multi-output pick head, eq. 3.3). A classification head
branches from the bottleneck (stage 5, stride 8): global pooling then one
fully connected layer, k classes; class c selects channel c (eq. 5.1-5.2).

Also the shared I/O types of every pick model in ``perception``:
:class:`Batch` (what a model trains on) and :class:`PickPrediction` (what it
answers). All pixel coordinates are (u, v) = (column, row) in the frame of
the model's input image, pixel centres at integers.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import torch
from torch import nn
import torch.nn.functional as F

from perception.networks.backbone import BackboneConfig, ResNet43Hourglass
from perception.networks.losses import sea_net_loss
from perception.data.segmentation import CLOSED_OPENING_FRACTION

GRIPPER_FEATURES = 2  # the opening fraction and the closed flag


@dataclass
class Batch:
    """A training batch in the model-input frame.

    Attributes:
        images: (N, 3, H, W) float32 in [0, 1], RGB.
        keypoints_uv: (N, k, 2) float32 pixels, model-input frame.
        labels: (N,) int64 class label (the channel that matters now).
        visible: (N, k) bool per-keypoint visibility.
        gripper_opening: (N,) float32 the fingers' measured opening as a fraction of fully open
            (the robot's own state), or None; needed by a model with ``gripper_input``.
    """

    images: torch.Tensor
    keypoints_uv: torch.Tensor
    labels: torch.Tensor
    visible: torch.Tensor
    gripper_opening: torch.Tensor | None = None

    @property
    def target_uv(self) -> torch.Tensor:
        """(N, 2) the keypoint of the labelled class."""
        idx = self.labels.view(-1, 1, 1).expand(-1, 1, 2)
        return self.keypoints_uv.gather(1, idx).squeeze(1)


@dataclass
class PickPrediction:
    """What a pick model answers, per image (model-input frame unless rescaled).

    Attributes:
        pick_uv: (N, 2) float, the chosen pick pixel.
        chosen: (N,) int64, the chosen channel / class.
        confidence: (N,) float in [0, 1] (SEA Net: class probability of the
            chosen class times the pixel probability within the read-out window).
        class_probs: (N, k) float, rows sum to 1 (one-hot for models without a head).
        channel_uv: (N, k, 2) float, every channel's argmax pixel (or NaN where a
            model has no such channel).
    """

    pick_uv: torch.Tensor
    chosen: torch.Tensor
    confidence: torch.Tensor
    class_probs: torch.Tensor
    channel_uv: torch.Tensor

    def rescaled(self, scale_u: float, scale_v: float) -> "PickPrediction":
        """Map pixels to another frame: u' = (u + 0.5) * scale_u - 0.5 (same for v)."""
        s = torch.tensor([scale_u, scale_v], dtype=self.pick_uv.dtype)
        f = lambda uv: (uv + 0.5) * s - 0.5  # noqa: E731
        return PickPrediction(f(self.pick_uv), self.chosen, self.confidence,
                              self.class_probs, f(self.channel_uv))


def argmax_uv(logits: torch.Tensor, subpixel_radius: int | None = None
              ) -> tuple[torch.Tensor, torch.Tensor]:
    """Per-channel image-wide softmax read-out.

    Args:
        logits: (N, k, H, W) float.
        subpixel_radius: None -> the integer argmax pixel; r -> the
            probability-weighted mean (soft-argmax) over the (2r+1)^2 window
            centred at the argmax.

    Returns:
        uv (N, k, 2) float pixels; mass (N, k) softmax probability inside the
        window (the argmax pixel's own probability when r is None).
    """
    n, k, h, w = logits.shape
    prob = F.softmax(logits.reshape(n, k, h * w).float(), dim=-1).reshape(n, k, h, w)
    flat = prob.reshape(n, k, h * w).argmax(-1)
    v0, u0 = (flat // w), (flat % w)
    if subpixel_radius is None:
        mass = prob.reshape(n, k, h * w).gather(-1, flat[..., None]).squeeze(-1)
        return torch.stack([u0, v0], -1).float(), mass
    r = int(subpixel_radius)
    offs = torch.arange(-r, r + 1)
    du, dv = torch.meshgrid(offs, offs, indexing="xy")  # (2r+1, 2r+1)
    uu = u0[..., None, None] + du
    vv = v0[..., None, None] + dv
    # a window over the border holds only the pixels inside it, each once (clamped indices would count the
    # border pixel again for every cell outside: a mass above 1, a mean pulled to the border)
    inside = ((uu >= 0) & (uu < w) & (vv >= 0) & (vv < h)).reshape(n, k, -1)
    uu, vv = uu.clamp(0, w - 1), vv.clamp(0, h - 1)
    win = prob.reshape(n, k, h * w).gather(-1, (vv * w + uu).reshape(n, k, -1)) * inside
    mass = win.sum(-1).clamp_min(1e-12)
    u = (win * uu.reshape(n, k, -1).float()).sum(-1) / mass
    v = (win * vv.reshape(n, k, -1).float()).sum(-1) / mass
    return torch.stack([u, v], -1), mass


def keypoint_attended_features(logits: torch.Tensor, features: torch.Tensor) -> torch.Tensor:
    """Features pooled under each channel's image-wide softmax.

    Args:
        logits: (N, k, H, W) keypoint logits.
        features: (N, C, H/s, W/s) feature map, s an integer.

    Returns:
        (N, k * C): for channel j, sum over cells of P_j(cell) * features(cell),
        where P_j is channel j's softmax summed over each s x s cell.
    """
    n, k, h, w = logits.shape
    fh, fw = features.shape[-2:]
    if h % fh or w % fw or h // fh != w // fw:
        raise ValueError(f"logits {h}x{w} are not an integer multiple of the features' {fh}x{fw}")
    prob = F.softmax(logits.reshape(n, k, h * w).float(), -1).reshape(n, k, h, w)
    cell = F.avg_pool2d(prob, h // fh, divisor_override=1)  # (N, k, fh, fw), sums to 1 per channel
    return torch.einsum("nkp,ncp->nkc", cell.reshape(n, k, -1), features.reshape(n, features.shape[1], -1)
                        .float()).reshape(n, -1)


@dataclass(frozen=True)
class SeaNetConfig:
    """SEA Net hyper-parameters.

    Attributes:
        num_keypoints: k, output channels = classes.
        width: hourglass width multiplier (1.0 = paper).
        batchnorm: batch norm in the hourglass (off in the paper).
        pooling: "avg" or "max" global pooling in the classification head.
        lam: weight of the class cross-entropy (eq. 5.3; 1 in the thesis).
        target_sigma_px: None = one-hot pixel targets (paper); else Gaussian.
        subpixel_radius: None = integer argmax (paper); else soft-argmax window radius.
        classify: False gives the plain multi-output pick network (ch. 3):
            no head, the labelled channel is read out, class loss off.
        head_lr_scale: the classification head's learning rate relative to the
            hourglass's (1 = one learning rate, as in the paper).
        head_norm: batch-normalise the pooled features before the fully
            connected layer (off in the paper). Max- or average-pooled
            bottleneck features vary little from image to image (measured: a
            spread across a batch ~5 % of their mean early in training), so
            without it the class head learns slowly.
        head_attend: the classification head also reads, for every keypoint
            channel, the stage-7 decoder features (1/4 resolution) pooled under
            that channel's softmax. Both are detached: the head reads them but
            the class loss does not train the decoder (it would share stage 7
            with the heatmaps; measured, not detaching cost 14 points of
            overall accuracy at 2 px after 6 epochs). Off in the paper.
            Globally pooled bottleneck features cannot tell an open gripper
            around a handle from a closed one (a few pixels of finger); the
            features where the keypoints are can (a linear probe on a trained
            checkpoint: 94.7% -> 95.8%).
        in_channels: input image channels (3: RGB, the thesis; a heightmap view may give 1 or 4,
            see perception.geometry.views).
        gripper_input: the classification head also reads the robot's own finger opening (a
            fraction of fully open) and whether it is under the closed threshold the demonstrations
            are cut at (perception.data.segmentation). From above the hand hides its fingers: the frames
            just before and after a grasp closes look alike, and every class error of image-only
            heads lay within three frames of such a cut. Off in the thesis (images only).
    """

    num_keypoints: int = 2
    width: float = 1.0
    batchnorm: bool = False
    pooling: str = "avg"
    lam: float = 1.0
    target_sigma_px: float | None = None
    subpixel_radius: int | None = None
    classify: bool = True
    head_lr_scale: float = 1.0
    head_norm: bool = False
    head_attend: bool = False
    in_channels: int = 3
    gripper_input: bool = False

    def __post_init__(self) -> None:
        if self.in_channels < 1:
            raise ValueError(f"in_channels must be >= 1, got {self.in_channels}")
        if not self.head_lr_scale > 0:
            raise ValueError(f"head_lr_scale must be > 0, got {self.head_lr_scale}")
        if self.num_keypoints < 1:
            raise ValueError(f"num_keypoints must be >= 1, got {self.num_keypoints}")
        if self.pooling not in ("avg", "max"):
            raise ValueError(f"pooling must be 'avg' or 'max', got {self.pooling!r}")
        if self.lam < 0:
            raise ValueError(f"lam must be >= 0, got {self.lam}")
        if self.target_sigma_px is not None and self.target_sigma_px <= 0:
            raise ValueError(f"target_sigma_px must be > 0 or None, got {self.target_sigma_px}")
        if self.subpixel_radius is not None and self.subpixel_radius < 1:
            raise ValueError(f"subpixel_radius must be >= 1 or None, got {self.subpixel_radius}")
        BackboneConfig(self.num_keypoints, self.width, self.batchnorm)


def gripper_features(opening_fraction: torch.Tensor) -> torch.Tensor:
    """(N,) finger opening fractions -> (N, 2): the fraction and the closed flag (1.0 / 0.0)."""
    f = opening_fraction.reshape(-1, 1).float()
    return torch.cat([f, (f < CLOSED_OPENING_FRACTION).float()], 1)


class SeaNet(nn.Module):
    """SEA Net. forward(images (N,C,H,W) float [0,1], gripper_opening (N,) or None)
    -> (logits (N,k,H,W), class_logits (N,k))."""

    kind = "sea_net"

    @classmethod
    def for_task(cls, num_keypoints: int, config: Any) -> SeaNet:
        """The network ``hsim train`` trains with a :class:`~perception.learning.task_train_config.TaskTrainConfig`."""
        return cls(SeaNetConfig(num_keypoints=num_keypoints, width=config.width, batchnorm=config.batchnorm,
                                target_sigma_px=config.target_sigma_px, subpixel_radius=config.subpixel_radius,
                                head_norm=config.head_norm, head_lr_scale=config.head_lr_scale,
                                lam=config.class_weight, head_attend=config.head_attend,
                                in_channels=config.in_channels, gripper_input=config.gripper_input))

    @classmethod
    def for_study(cls, num_keypoints: int, p: Any) -> SeaNet:
        """The network a thesis study trains under preset ``p`` (:class:`perception.studies.study.StudyPreset`)."""
        return cls(SeaNetConfig(num_keypoints, p.width, False, p.pooling, 1.0, p.target_sigma_px, p.subpixel_radius,
                                head_lr_scale=p.head_lr_scale, head_norm=p.head_norm))

    def __init__(self, config: SeaNetConfig = SeaNetConfig()) -> None:
        super().__init__()
        self.config = config
        self.hourglass = ResNet43Hourglass(BackboneConfig(config.num_keypoints, config.width, config.batchnorm),
                                           in_channels=config.in_channels)
        c = self.hourglass.bottleneck_channels
        if config.head_attend:
            c += config.num_keypoints * self.hourglass.quarter_channels
        if config.gripper_input:
            c += GRIPPER_FEATURES
        self.head_norm = nn.BatchNorm1d(c) if config.head_norm else nn.Identity()
        self.classifier = nn.Linear(c, config.num_keypoints)

    def forward(self, images: torch.Tensor, gripper_opening: torch.Tensor | None = None
                ) -> tuple[torch.Tensor, torch.Tensor]:
        z = self.hourglass.encode(images)
        logits, quarter = self.hourglass.decode_with_features(z)
        pooled = z.mean((2, 3)) if self.config.pooling == "avg" else z.amax((2, 3))
        if self.config.head_attend:
            pooled = torch.cat([pooled, keypoint_attended_features(logits.detach(), quarter.detach())], 1)
        if self.config.gripper_input:
            if gripper_opening is None or len(gripper_opening) != len(images):
                raise ValueError("this SEA Net's class head reads the gripper's opening: pass one per image")
            pooled = torch.cat([pooled, gripper_features(gripper_opening).to(pooled.dtype)], 1)
        if self.training and len(pooled) == 1 and isinstance(self.head_norm, nn.BatchNorm1d):
            norm = self.head_norm  # a batch of one has no batch statistics: use the running ones
            normed = F.batch_norm(pooled, norm.running_mean, norm.running_var, norm.weight, norm.bias, False, 0.0,
                                  norm.eps)
            return logits, self.classifier(normed)
        return logits, self.classifier(self.head_norm(pooled))

    def optimizer_groups(self, lr: float) -> list[dict]:
        """Adam parameter groups: the hourglass at ``lr``, the head at ``lr * head_lr_scale``."""
        return [{"params": list(self.hourglass.parameters()), "lr": lr},
                {"params": list(self.classifier.parameters()) + list(self.head_norm.parameters()),
                 "lr": lr * self.config.head_lr_scale}]

    def loss(self, batch: Batch) -> tuple[torch.Tensor, dict[str, float]]:
        logits, class_logits = self(batch.images, batch.gripper_opening)
        cfg = self.config
        lam = cfg.lam if cfg.classify else 0.0
        return sea_net_loss(logits, class_logits, batch.keypoints_uv, batch.labels, batch.visible,
                            lam, cfg.target_sigma_px)

    @torch.no_grad()
    def predict(self, images: torch.Tensor, labels: torch.Tensor | None = None,
                gripper_opening: torch.Tensor | None = None) -> PickPrediction:
        """Inference. ``labels`` is used only when ``classify`` is False (oracle channel choice)."""
        logits, class_logits = self(images, gripper_opening)
        uv, mass = argmax_uv(logits, self.config.subpixel_radius)
        probs = F.softmax(class_logits.float(), -1)
        if self.config.classify or labels is None:
            chosen = probs.argmax(-1)
        else:
            chosen = labels.long()
        idx = torch.arange(len(chosen))
        return PickPrediction(uv[idx, chosen], chosen, probs[idx, chosen] * mass[idx, chosen], probs, uv)
