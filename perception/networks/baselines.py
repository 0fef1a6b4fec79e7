"""The thesis's comparison models (sections 4.2 and 6.4.1), in plain torch.

* :class:`TransporterPickNet` -- Transporter Networks' pick net: the same
  ResNet43_8s hourglass with one output channel and one image-wide softmax,
  trained on the labelled target pixel only.
* :class:`RegressionNet` -- a ResNet-50 (bottleneck blocks 3-4-6-3, batch norm,
  as in He et al. 2016; width multiplier) + a fully connected layer regressing
  the target's normalised (x, y) = ((u + 0.5) / W, (v + 0.5) / H), MSE loss.
* :class:`YoloDetector` -- a single-stage detector in the spirit of the thesis's
  modified YOLO: the ResNet43 encoder (stride 8) then a 1x1 head predicting,
  per grid cell, an objectness and the box centre's offset in the cell; boxes
  are a fixed 25x25 px (in the dataset frame), so width and height are not
  learnt; the pick point is the centre of the most confident box. YOLO v1's
  loss: lambda_coord = 5 on the responsible cell's centre, objectness
  squared error with lambda_noobj = 0.5 elsewhere.

Models without a classification head answer class_probs and channel_uv as
NaN and chosen = -1 (see :class:`perception.networks.sea_net.PickPrediction`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import torch
from torch import nn
import torch.nn.functional as F

from perception.networks.backbone import BackboneConfig, ResNet43Hourglass, _scaled
from perception.networks.losses import multi_output_pick_loss
from perception.networks.sea_net import Batch, PickPrediction, argmax_uv

YOLO_BOX_PX = 25.0

# The closed-loop baseline's channels (roles, not objects): Transporter Networks
# pick with one net and place with another; here both are channels of one hourglass. Each primitive
# declares the role of each of its keypoints (``transporter_roles`` of hsim's actions): the pick point,
# the nut centre that gives the grasp's yaw, the place point.
TRANSPORTER_NUM_ROLES = 3


def _headless(pick_uv: torch.Tensor, confidence: torch.Tensor, k: int) -> PickPrediction:
    n = len(pick_uv)
    nan = torch.full((n, k), float("nan"))
    return PickPrediction(pick_uv.float(), torch.full((n,), -1, dtype=torch.long), confidence.float(),
                          nan, torch.full((n, k, 2), float("nan")))


@dataclass(frozen=True)
class TransporterConfig:
    """Transporter pick net.

    Attributes:
        num_keypoints: only sizes the (NaN) per-keypoint outputs of :meth:`TransporterPickNet.predict`.
        channels: output channels. 1 is Transporter Networks' pick net (the
            offline studies). The closed-loop baseline uses 3 *role* channels
            (the actions' transporter_roles): the pick point, the nut centre that gives the
            grasp yaw, and the place point (see
            :mod:`perception.policies.transporter_policy`). A role is not an object, so
            the network still has to find the right object.
        in_channels: input image channels (3: RGB; see perception.geometry.views for the others).
    """

    num_keypoints: int = 2
    width: float = 1.0
    batchnorm: bool = False
    target_sigma_px: float | None = None
    subpixel_radius: int | None = None
    channels: int = 1
    in_channels: int = 3

    def __post_init__(self) -> None:
        if self.num_keypoints < 1:
            raise ValueError(f"num_keypoints must be >= 1, got {self.num_keypoints}")
        if self.channels < 1:
            raise ValueError(f"channels must be >= 1, got {self.channels}")
        BackboneConfig(self.channels, self.width, self.batchnorm)


class TransporterPickNet(nn.Module):
    """images (N,3,H,W) -> logits (N,channels,H,W); one softmax over all pixels per channel."""

    kind = "transporter"

    @classmethod
    def for_task(cls, num_keypoints: int, config: Any) -> TransporterPickNet:
        """The closed-loop baseline ``hsim train --model transporter`` trains: one channel per role."""
        return cls(TransporterConfig(num_keypoints=num_keypoints, channels=TRANSPORTER_NUM_ROLES, width=config.width,
                                     batchnorm=config.batchnorm, target_sigma_px=config.target_sigma_px,
                                     subpixel_radius=config.subpixel_radius, in_channels=config.in_channels))

    @classmethod
    def for_study(cls, num_keypoints: int, p: Any) -> TransporterPickNet:
        return cls(TransporterConfig(num_keypoints, p.width, False, p.target_sigma_px, p.subpixel_radius))

    def __init__(self, config: TransporterConfig = TransporterConfig()) -> None:
        super().__init__()
        self.config = config
        self.hourglass = ResNet43Hourglass(BackboneConfig(config.channels, config.width, config.batchnorm),
                                           in_channels=config.in_channels)

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        return self.hourglass(images)

    def loss(self, batch: Batch) -> tuple[torch.Tensor, dict[str, float]]:
        """The offline studies' loss: the single channel on the labelled class's keypoint."""
        loss = multi_output_pick_loss(self(batch.images)[:, :1], batch.target_uv[:, None], None,
                                      self.config.target_sigma_px)
        return loss, {"pick": float(loss.detach())}

    def role_loss(self, images: torch.Tensor, role_uv: torch.Tensor, role_visible: torch.Tensor) -> torch.Tensor:
        """Cross-entropy of every role channel on its target pixel (N, channels, 2), masked by visibility."""
        return multi_output_pick_loss(self(images), role_uv, role_visible, self.config.target_sigma_px)

    @torch.no_grad()
    def predict(self, images: torch.Tensor, labels: torch.Tensor | None = None) -> PickPrediction:
        uv, mass = argmax_uv(self(images)[:, :1], self.config.subpixel_radius)
        return _headless(uv[:, 0], mass[:, 0], self.config.num_keypoints)


@dataclass(frozen=True)
class RegressionConfig:
    """ResNet-50 regression: width multiplies 64/128/256/512 (x4 expansion)."""

    num_keypoints: int = 2
    width: float = 1.0
    blocks: tuple[int, int, int, int] = (3, 4, 6, 3)

    def __post_init__(self) -> None:
        if not 0 < self.width <= 4:
            raise ValueError(f"width must be in (0, 4], got {self.width}")
        if len(self.blocks) != 4 or min(self.blocks) < 1:
            raise ValueError(f"blocks must be four positive counts, got {self.blocks}")


class _Bottleneck(nn.Module):
    expansion = 4

    def __init__(self, c_in: int, planes: int, stride: int) -> None:
        super().__init__()
        c_out = planes * self.expansion
        self.conv1, self.bn1 = nn.Conv2d(c_in, planes, 1, bias=False), nn.BatchNorm2d(planes)
        self.conv2, self.bn2 = nn.Conv2d(planes, planes, 3, stride, 1, bias=False), nn.BatchNorm2d(planes)
        self.conv3, self.bn3 = nn.Conv2d(planes, c_out, 1, bias=False), nn.BatchNorm2d(c_out)
        self.down = None
        if stride != 1 or c_in != c_out:
            self.down = nn.Sequential(nn.Conv2d(c_in, c_out, 1, stride, bias=False), nn.BatchNorm2d(c_out))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = F.relu(self.bn1(self.conv1(x)))
        y = F.relu(self.bn2(self.conv2(y)))
        y = self.bn3(self.conv3(y))
        return F.relu(y + (x if self.down is None else self.down(x)))


class ResNet50(nn.Module):
    """ResNet-50 feature extractor: (N,3,H,W) -> (N, 2048*width) globally average-pooled."""

    def __init__(self, width: float = 1.0, blocks: tuple[int, int, int, int] = (3, 4, 6, 3)) -> None:
        super().__init__()
        c = _scaled(64, width)
        self.stem = nn.Sequential(nn.Conv2d(3, c, 7, 2, 3, bias=False), nn.BatchNorm2d(c), nn.ReLU(inplace=True),
                                  nn.MaxPool2d(3, 2, 1))
        layers = []
        for i, (planes, n) in enumerate(zip((64, 128, 256, 512), blocks)):
            p = _scaled(planes, width)
            for j in range(n):
                layers.append(_Bottleneck(c, p, 2 if (j == 0 and i > 0) else 1))
                c = p * _Bottleneck.expansion
        self.layers = nn.Sequential(*layers)
        self.out_channels = c
        for m in self.modules():
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.layers(self.stem(x)).mean((2, 3))


class RegressionNet(nn.Module):
    """images (N,3,H,W) -> normalised (x, y) in about [0, 1], (N, 2)."""

    kind = "regression"

    @classmethod
    def for_study(cls, num_keypoints: int, p: Any) -> RegressionNet:
        return cls(RegressionConfig(num_keypoints, p.regression_width))

    def __init__(self, config: RegressionConfig = RegressionConfig()) -> None:
        super().__init__()
        self.config = config
        self.backbone = ResNet50(config.width, config.blocks)
        self.fc = nn.Linear(self.backbone.out_channels, 2)

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        return self.fc(self.backbone(images))

    def loss(self, batch: Batch) -> tuple[torch.Tensor, dict[str, float]]:
        h, w = batch.images.shape[-2:]
        xy = (batch.target_uv + 0.5) / torch.tensor([w, h], dtype=torch.float32)
        loss = F.mse_loss(self(batch.images), xy)
        return loss, {"mse": float(loss.detach())}

    @torch.no_grad()
    def predict(self, images: torch.Tensor, labels: torch.Tensor | None = None) -> PickPrediction:
        h, w = images.shape[-2:]
        uv = self(images) * torch.tensor([w, h], dtype=torch.float32) - 0.5
        return _headless(uv, torch.ones(len(uv)), self.config.num_keypoints)


@dataclass(frozen=True)
class YoloConfig:
    """Single-stage detector on the ResNet43 encoder (grid stride 8).

    Attributes:
        box_px: the fixed box side in model-input pixels (25 px at 224 -> 12.5 at 112).
        lambda_coord, lambda_noobj: YOLO v1's loss weights.
    """

    num_keypoints: int = 2
    width: float = 1.0
    batchnorm: bool = False
    box_px: float = YOLO_BOX_PX
    lambda_coord: float = 5.0
    lambda_noobj: float = 0.5

    def __post_init__(self) -> None:
        if self.box_px <= 0:
            raise ValueError(f"box_px must be > 0, got {self.box_px}")
        BackboneConfig(1, self.width, self.batchnorm)


class YoloDetector(nn.Module):
    """images (N,3,H,W) -> grid (N, 3, H/8, W/8): objectness logit, x and y offset logits."""

    kind = "yolo"
    stride = 8

    @classmethod
    def for_study(cls, num_keypoints: int, p: Any) -> YoloDetector:
        return cls(YoloConfig(num_keypoints, p.width, False, YOLO_BOX_PX * p.input_hw[1] / 224.0))

    def __init__(self, config: YoloConfig = YoloConfig()) -> None:
        super().__init__()
        self.config = config
        hg = ResNet43Hourglass(BackboneConfig(1, config.width, config.batchnorm))
        self.encoder = nn.ModuleDict({"stem": hg.stem, "stage2": hg.stage2, "stage3": hg.stage3,
                                      "stage4": hg.stage4, "stage5": hg.stage5})
        self.head = nn.Conv2d(hg.bottleneck_channels, 3, 1)

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        e = self.encoder
        x = F.relu(e["stem"](images))
        return self.head(e["stage5"](e["stage4"](e["stage3"](e["stage2"](x)))))

    def loss(self, batch: Batch) -> tuple[torch.Tensor, dict[str, float]]:
        grid = self(batch.images)
        n, _, gh, gw = grid.shape
        s = self.stride
        c = (batch.target_uv + 0.5) / s  # centre in cell units
        ci = c.floor().long()
        ci[:, 0].clamp_(0, gw - 1)
        ci[:, 1].clamp_(0, gh - 1)
        off = c - ci.float()
        obj_target = torch.zeros(n, gh, gw)
        idx = torch.arange(n)
        obj_target[idx, ci[:, 1], ci[:, 0]] = 1.0
        cfg = self.config
        w_obj = torch.where(obj_target > 0, torch.ones_like(obj_target), torch.full_like(obj_target, cfg.lambda_noobj))
        # Binary cross-entropy on the objectness logit (YOLO v3's choice): YOLO v1's squared
        # error on a sigmoid collapses here to "no object anywhere" (one positive cell against
        # ~200 negatives, and the sigmoid's gradient vanishes there), measured: 0 % at 20 px.
        obj_loss = (w_obj * F.binary_cross_entropy_with_logits(grid[:, 0], obj_target, reduction="none")
                    ).sum((1, 2)).mean()
        pred_off = torch.sigmoid(grid[idx, 1:3, ci[:, 1], ci[:, 0]])
        coord = cfg.lambda_coord * ((pred_off - off) ** 2).sum(-1).mean()
        return obj_loss + coord, {"obj": float(obj_loss.detach()), "coord": float(coord.detach())}

    @torch.no_grad()
    def predict(self, images: torch.Tensor, labels: torch.Tensor | None = None) -> PickPrediction:
        grid = self(images)
        n, _, gh, gw = grid.shape
        obj = torch.sigmoid(grid[:, 0]).reshape(n, -1)
        conf, flat = obj.max(-1)
        gy, gx = flat // gw, flat % gw
        idx = torch.arange(n)
        off = torch.sigmoid(grid[idx, 1:3, gy, gx])
        centre = (torch.stack([gx, gy], -1).float() + off) * self.stride - 0.5
        return _headless(centre, conf, self.config.num_keypoints)

    def boxes_uv(self, pred: PickPrediction) -> torch.Tensor:
        """(N, 4) fixed-size boxes (u0, v0, u1, v1) around the predicted centres, model-input frame."""
        h = self.config.box_px / 2
        return torch.cat([pred.pick_uv - h, pred.pick_uv + h], -1)
