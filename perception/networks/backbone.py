"""The Transporter Networks ResNet43_8s hourglass, in plain torch.

Layout (ravens' ``ResNet43_8s``; filters are multiplied by ``width``):

    stem   3x3 conv, 64                                  stride 1
    stage2 conv block [64, 64, 64]   + identity block    stride 1
    stage3 conv block [128]*3 s2     + identity block    stride 2
    stage4 conv block [256]*3 s2     + identity block    stride 4
    stage5 conv block [512]*3 s2     + identity block    stride 8   <- bottleneck
    stage6 conv block [256]*3        + identity block    stride 8
    up x2, stage7 [128]*3 (conv + identity)              stride 4
    up x2, stage8 [64]*3                                 stride 2
    up x2, stage9 [16, 16, k] conv + identity, no final ReLU   stride 1

A conv block is 1x1 (stride s) -> kxk -> 1x1 with a 1x1 (stride s) projection
shortcut; an identity block is 1x1 -> kxk -> 1x1 with an identity shortcut.
Batch norm is off by default, as in the thesis and ravens. The output has the
input's height and width; both must be divisible by 8.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn
import torch.nn.functional as F


def _scaled(filters: int, width: float, minimum: int = 4) -> int:
    return max(minimum, int(round(filters * width)))


@dataclass(frozen=True)
class BackboneConfig:
    """Hourglass hyper-parameters.

    Attributes:
        out_channels: k, channels of the full-resolution output (logits).
        width: multiplier on every filter count (1.0 = the paper's 64..512).
        batchnorm: insert BatchNorm2d after each convolution (off in the paper).
        kernel_size: spatial kernel of the middle convolution of each block.
    """

    out_channels: int = 1
    width: float = 1.0
    batchnorm: bool = False
    kernel_size: int = 3

    def __post_init__(self) -> None:
        if self.out_channels < 1:
            raise ValueError(f"out_channels must be >= 1, got {self.out_channels}")
        if not 0.0 < self.width <= 4.0:
            raise ValueError(f"width must be in (0, 4], got {self.width}")
        if self.kernel_size < 1 or self.kernel_size % 2 == 0:
            raise ValueError(f"kernel_size must be odd and positive, got {self.kernel_size}")


class _Block(nn.Module):
    """Bottleneck residual block (conv block if ``project`` else identity block)."""

    def __init__(self, c_in: int, filters: tuple[int, int, int], kernel_size: int,
                 stride: int, project: bool, batchnorm: bool, final_relu: bool) -> None:
        super().__init__()
        f1, f2, f3 = filters
        self.conv1 = nn.Conv2d(c_in, f1, 1, stride=stride)
        self.conv2 = nn.Conv2d(f1, f2, kernel_size, padding=kernel_size // 2)
        self.conv3 = nn.Conv2d(f2, f3, 1)
        norm = (lambda c: nn.BatchNorm2d(c)) if batchnorm else (lambda c: nn.Identity())
        self.bn1, self.bn2, self.bn3 = norm(f1), norm(f2), norm(f3)
        if project:
            self.shortcut: nn.Module = nn.Sequential(nn.Conv2d(c_in, f3, 1, stride=stride), norm(f3))
        else:
            if c_in != f3 or stride != 1:
                raise ValueError(f"identity block needs c_in == f3 and stride 1, got {c_in}, {f3}, {stride}")
            self.shortcut = nn.Identity()
        self.final_relu = final_relu

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = F.relu(self.bn1(self.conv1(x)))
        y = F.relu(self.bn2(self.conv2(y)))
        y = self.bn3(self.conv3(y))
        y = y + self.shortcut(x)
        return F.relu(y) if self.final_relu else y


def _stage(c_in: int, f: int, cfg: BackboneConfig, stride: int,
           last: tuple[int, int, int] | None = None, final_relu: bool = True) -> tuple[nn.Sequential, int]:
    filters = last if last is not None else (f, f, f)
    blocks = nn.Sequential(
        _Block(c_in, filters, cfg.kernel_size, stride, True, cfg.batchnorm, final_relu),
        _Block(filters[2], filters, cfg.kernel_size, 1, False, cfg.batchnorm, final_relu),
    )
    return blocks, filters[2]


class ResNet43Hourglass(nn.Module):
    """ResNet43_8s: images (N, C_in, H, W) float -> logits (N, k, H, W) float.

    ``forward_features`` also returns the bottleneck (stage 5) features
    (N, bottleneck_channels, H/8, W/8), where SEA Net's classification head
    branches off.
    """

    def __init__(self, config: BackboneConfig, in_channels: int = 3) -> None:
        super().__init__()
        self.config = config
        w = config.width
        c64, c128, c256, c512, c16 = (_scaled(f, w) for f in (64, 128, 256, 512, 16))
        stem = [nn.Conv2d(in_channels, c64, 3, padding=1)]
        if config.batchnorm:
            stem.append(nn.BatchNorm2d(c64))
        self.stem = nn.Sequential(*stem)
        self.stage2, c = _stage(c64, c64, config, 1)
        self.stage3, c = _stage(c, c128, config, 2)
        self.stage4, c = _stage(c, c256, config, 2)
        self.stage5, c = _stage(c, c512, config, 2)
        self.bottleneck_channels = c
        self.stage6, c = _stage(c, c256, config, 1)
        self.stage7, c = _stage(c, c128, config, 1)
        self.quarter_channels = c
        self.stage8, c = _stage(c, c64, config, 1)
        k = config.out_channels
        self.stage9, c = _stage(c, c16, config, 1, last=(c16, c16, k), final_relu=False)
        for m in self.modules():
            if isinstance(m, nn.Conv2d):
                nn.init.xavier_uniform_(m.weight)  # glorot_uniform, as in ravens
                nn.init.zeros_(m.bias)

    def encode(self, images: torch.Tensor) -> torch.Tensor:
        """images (N, C_in, H, W) -> bottleneck features (N, C_b, H/8, W/8)."""
        n, _, h, w = images.shape
        if h % 8 or w % 8:
            raise ValueError(f"input height and width must be divisible by 8, got {h}x{w}")
        x = F.relu(self.stem(images))
        return self.stage5(self.stage4(self.stage3(self.stage2(x))))

    def decode(self, bottleneck: torch.Tensor) -> torch.Tensor:
        """bottleneck (N, C_b, h, w) -> logits (N, k, 8h, 8w)."""
        return self.decode_with_features(bottleneck)[0]

    def decode_with_features(self, bottleneck: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """bottleneck (N, C_b, h, w) -> (logits (N, k, 8h, 8w), stage-7 features (N, C_7, 2h, 2w))."""
        x = self.stage6(bottleneck)
        x = self.stage7(F.interpolate(x, scale_factor=2.0, mode="bilinear", align_corners=False))
        quarter = x
        for stage in (self.stage8, self.stage9):
            x = F.interpolate(x, scale_factor=2.0, mode="bilinear", align_corners=False)
            x = stage(x)
        return x, quarter

    def forward_features(self, images: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        z = self.encode(images)
        return self.decode(z), z

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        return self.forward_features(images)[0]
