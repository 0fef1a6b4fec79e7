"""The keypoint dataset interface every pick model in ``perception`` trains on.

A sample is one image (RGB, or the channels of a perception view,
:mod:`perception.geometry.views`), k keypoints in pixels of that image, one class label
(which keypoint matters now) and a per-keypoint visibility mask. Synthetic
datasets (:mod:`perception.data.synthetic`) and robot demonstrations both produce
it. No torch here: this module imports fast.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, Sequence

import numpy as np


@dataclass(frozen=True)
class KeypointSample:
    """One training/test sample.

    Attributes:
        image_rgb: (H, W, 3) uint8, RGB.
        keypoints_uv: (k, 2) float32, pixels (u = column, v = row; pixel centres at integers).
        label: class index in [0, k), the keypoint (channel) that matters now.
        visible: (k,) bool, False where a keypoint is not in view (its loss and metrics are skipped).
    """

    image_rgb: np.ndarray
    keypoints_uv: np.ndarray
    label: int
    visible: np.ndarray


class KeypointDatasetLike(Protocol):
    """Anything indexable that yields :class:`KeypointSample` (e.g. a robot-demo dataset)."""

    def __len__(self) -> int: ...

    def __getitem__(self, index: int) -> KeypointSample: ...


@dataclass
class KeypointDataset:
    """An in-memory keypoint dataset (arrays stacked on axis 0).

    Attributes:
        images_rgb: (N, H, W, C) uint8: RGB (C = 3), or a perception view's channels.
        keypoints_uv: (N, k, 2) float32 pixels of those images.
        labels: (N,) int64.
        visible: (N, k) bool.
        groups: (N,) int64, e.g. the demonstration each frame comes from (-1: none).
        keypoint_names: k names, channel order.
        keypoints_world_m: (N, k, 3) world positions of the keypoints, metres, or None (synthetic data).
        camera_K: (N, 3, 3) intrinsics of the camera each frame was seen with, or None.
        T_world_cam: (N, 4, 4) that camera's pose, or None; with the two above, predictions in a view's
            pixels can be scored in the camera's pixels (perception.learning.task_training.camera_pixel_frames).
        gripper_opening: (N,) float32 the robot's finger opening at each frame, a fraction of fully
            open, or None (synthetic data; a model with ``gripper_input`` needs it).
    """

    images_rgb: np.ndarray
    keypoints_uv: np.ndarray
    labels: np.ndarray
    visible: np.ndarray
    groups: np.ndarray
    keypoint_names: tuple[str, ...]
    keypoints_world_m: np.ndarray | None = None
    camera_K: np.ndarray | None = None
    T_world_cam: np.ndarray | None = None
    gripper_opening: np.ndarray | None = None

    def __post_init__(self) -> None:
        n = len(self.images_rgb)
        if self.images_rgb.ndim != 4 or self.images_rgb.dtype != np.uint8:
            raise ValueError(f"images_rgb must be (N, H, W, C) uint8, got {self.images_rgb.shape} {self.images_rgb.dtype}")
        k = len(self.keypoint_names)
        if self.keypoints_uv.shape != (n, k, 2):
            raise ValueError(f"keypoints_uv must be {(n, k, 2)}, got {self.keypoints_uv.shape}")
        if self.labels.shape != (n,) or self.visible.shape != (n, k) or self.groups.shape != (n,):
            raise ValueError(f"labels/visible/groups shapes {self.labels.shape}/{self.visible.shape}/"
                             f"{self.groups.shape} do not match N={n}, k={k}")
        if self.gripper_opening is not None and self.gripper_opening.shape != (n,):
            raise ValueError(f"gripper_opening must be ({n},), got {self.gripper_opening.shape}")
        if n and (self.labels.min() < 0 or self.labels.max() >= k):
            raise ValueError(f"labels must lie in [0, {k}), got range [{self.labels.min()}, {self.labels.max()}]")

    def __len__(self) -> int:
        return len(self.images_rgb)

    def __getitem__(self, index: int) -> KeypointSample:
        return KeypointSample(self.images_rgb[index], self.keypoints_uv[index],
                              int(self.labels[index]), self.visible[index])

    @property
    def num_keypoints(self) -> int:
        return len(self.keypoint_names)

    @property
    def image_hw(self) -> tuple[int, int]:
        return int(self.images_rgb.shape[1]), int(self.images_rgb.shape[2])

    def subset(self, indices: Sequence[int] | np.ndarray) -> "KeypointDataset":
        idx = np.asarray(indices, dtype=np.int64)

        def pick(a: np.ndarray | None) -> np.ndarray | None:
            return None if a is None else a[idx]

        return KeypointDataset(self.images_rgb[idx], self.keypoints_uv[idx], self.labels[idx],
                               self.visible[idx], self.groups[idx], self.keypoint_names,
                               pick(self.keypoints_world_m), pick(self.camera_K), pick(self.T_world_cam),
                               pick(self.gripper_opening))

    @staticmethod
    def concatenate(parts: Sequence["KeypointDataset"]) -> "KeypointDataset":
        """One dataset of several with the same keypoints (optional arrays kept where every part has them)."""
        def cat(name: str) -> np.ndarray | None:
            arrays = [getattr(p, name) for p in parts]
            return None if any(a is None for a in arrays) else np.concatenate(arrays)

        return KeypointDataset(*(cat(n) for n in ("images_rgb", "keypoints_uv", "labels", "visible", "groups")),
                               parts[0].keypoint_names, cat("keypoints_world_m"), cat("camera_K"), cat("T_world_cam"),
                               cat("gripper_opening"))

    @property
    def target_uv(self) -> np.ndarray:
        """(N, 2) the keypoint of each sample's class."""
        return self.keypoints_uv[np.arange(len(self)), self.labels]

    @staticmethod
    def stack(samples: Sequence[KeypointSample], keypoint_names: Sequence[str],
              groups: Sequence[int] | None = None) -> "KeypointDataset":
        """Stack any samples (e.g. from a :class:`KeypointDatasetLike`) into arrays."""
        n = len(samples)
        return KeypointDataset(
            np.stack([s.image_rgb for s in samples]).astype(np.uint8),
            np.stack([s.keypoints_uv for s in samples]).astype(np.float32),
            np.array([s.label for s in samples], np.int64),
            np.stack([s.visible for s in samples]).astype(bool),
            np.full(n, -1, np.int64) if groups is None else np.asarray(groups, np.int64),
            tuple(keypoint_names),
        )
