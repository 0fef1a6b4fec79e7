"""The settings of SEA Net training on a task's demonstrations, apart from the training.

Torch-free, so that the command line builds ``hsim train``'s flags (and every
other verb starts) without importing torch; :mod:`perception.learning.task_training`
trains with them.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from perception.networks.models import TASK_MODELS



@dataclass(frozen=True)
class TaskTrainConfig:
    """Hyper-parameters of SEA Net training on demonstrations.

    Attributes:
        view: what the network looks at: "heightmap" (a calibrated top-down reprojection of the depth,
            perception.geometry.views) or "camera" (the camera image, as in the thesis).
        channels: the view's input channels: "height" and/or "rgb" (heightmap), "rgb" and/or "depth" (camera).
        width: hourglass width multiplier (0.25: 16..128 filters, sized for two CPU cores).
        batchnorm: batch normalisation after every convolution of the hourglass (off in the thesis).
        steps: optimiser steps (a schedule in steps, whatever the number of demonstrations).
        eval_every: validate every this many steps; the best validated weights are kept.
        patience: stop once this many validations in a row have not beaten the best score (0:
            train every step). The schedule is the same either way; what stops early is the
            training that has stopped learning.
        val_stride: the periodic validations score every n-th held-out frame (the kept weights are
            scored on every frame at the end, for the report).
        batch_size / lr: Adam settings (cosine decay over the steps).
        augment: geometric augmentation consistent with the camera (a heightmap: rotations about the
            vertical and shifts, both exact; a camera image: small shifts) and photometric (rgb channels).
        max_shift_px: largest augmentation shift, pixels of the view.
        max_rotation_deg: largest heightmap rotation. Not the full circle: the task's layout has a
            direction (the robot on one side, peg1 left of peg2 as seen from it) that tells two pegs
            of nearly one size apart; a few tens of degrees cover a moved camera and wider layouts.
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
        gripper_input: the class head also reads the robot's own finger opening (see
            SeaNetConfig); the training frames must carry it. Off in the thesis.
        model: "sea_net", or "transporter" for the closed-loop baseline (role
            channels, no class head; the class settings are then unused).
        num_threads: torch threads.
        device: where to train: auto (CUDA when present), cpu or cuda; the weights are kept on the CPU.
        seed: initialisation, batch order and augmentation.
        progress: tqdm bars.
    """

    view: str = field(default="heightmap", metadata={"choices": ("heightmap", "camera")})
    channels: tuple[str, ...] = ("height",)
    width: float = 0.25
    batchnorm: bool = False
    steps: int = 1600
    eval_every: int = 200
    patience: int = 0
    val_stride: int = 1
    batch_size: int = 16
    lr: float = 1e-3
    augment: bool = True
    max_shift_px: int = 12
    max_rotation_deg: float = 20.0
    target_sigma_px: float | None = 1.0
    subpixel_radius: int | None = 2
    head_norm: bool = True
    head_lr_scale: float = 10.0
    class_weight: float = 10.0
    head_attend: bool = True
    gripper_input: bool = field(default=True, metadata={"flag": "--no-gripper-input"})
    model: str = field(default="sea_net", metadata={"choices": TASK_MODELS})
    num_threads: int | None = field(default=None, metadata={"flag": "--threads"})
    device: str = field(default="auto", metadata={"choices": ("auto", "cpu", "cuda")})
    seed: int = 0
    progress: bool = field(default=True, metadata={"cli": False})

    def __post_init__(self) -> None:
        object.__setattr__(self, "channels", tuple(self.channels))
        if not self.width > 0:
            raise ValueError(f"width must be > 0, got {self.width}")
        if self.steps < 1 or self.eval_every < 1 or self.batch_size < 1:
            raise ValueError(f"steps, eval_every and batch_size must be >= 1, got {self.steps}, {self.eval_every}, "
                             f"{self.batch_size}")
        if self.patience < 0:
            raise ValueError(f"patience must be >= 0 (0: no early stop), got {self.patience}")
        if self.val_stride < 1:
            raise ValueError(f"val_stride must be >= 1, got {self.val_stride}")
        if not self.lr > 0:
            raise ValueError(f"lr must be > 0, got {self.lr}")
        if self.max_shift_px < 0:
            raise ValueError(f"max_shift_px must be >= 0, got {self.max_shift_px}")
        if not 0.0 <= self.max_rotation_deg <= 180.0:
            raise ValueError(f"max_rotation_deg must be in [0, 180], got {self.max_rotation_deg}")
        if self.model not in TASK_MODELS:
            raise ValueError(f"model must be one of {TASK_MODELS}, got {self.model!r}")
        if self.view not in ("heightmap", "camera"):
            raise ValueError(f"view must be 'heightmap' or 'camera', got {self.view!r}")

    @property
    def in_channels(self) -> int:
        return sum(3 if c == "rgb" else 1 for c in self.channels)
