"""What SEA Net is taught and scored against on a task's frames: the model it trains, its targets (a channel per
keypoint; the Transporter baseline's roles), geometric augmentation, predictions and the task's metrics.

Torch and numpy on a :class:`~perception.data.keypoint_data.KeypointDataset`; the simulator never appears.
:func:`perception.learning.task_training.train_on_task` trains with these.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import torch
import torch.nn.functional as F

from perception.data.keypoint_data import KeypointDataset
from perception.data.metrics import SIGMA_LENIENT_PX, SIGMA_STRICT_PX, keypoint_similarity
from perception.networks.sea_net import SeaNet, argmax_uv
from perception.networks.models import model_spec
from perception.learning.task_train_config import TaskTrainConfig
from perception.learning.device import model_device
from perception.learning.training import _to_tensor
from perception.geometry.views import ViewSpec

GAMMA = 0.5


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
    """The network of ``config.model`` (a row of :data:`perception.networks.models.MODELS`), built for a task."""
    network, _config = model_spec(config.model).classes()
    return network.for_task(num_keypoints, config)


@torch.no_grad()
def predict_frames(model: SeaNet, images_rgb: np.ndarray, num_classes: int, batch_size: int = 32,
                   gripper_opening: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Returns class probabilities (N, C), every channel's pixel (N, K, 2), and its window mass (N, K).

    ``gripper_opening`` (N,): each frame's finger opening, for a model whose class head reads it.
    """
    model.eval()
    probs, uvs, masses = [], [], []
    for b in range(0, len(images_rgb), batch_size):
        grip = None if gripper_opening is None else torch.from_numpy(
            np.asarray(gripper_opening[b:b + batch_size], np.float32))
        dev = model_device(model)
        logits, class_logits = model(_to_tensor(images_rgb[b:b + batch_size], False).to(dev),
                                     None if grip is None else grip.to(dev))
        logits, class_logits = logits.cpu(), class_logits.cpu()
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
        logits = model(_to_tensor(images_rgb[b:b + batch_size], False).to(model_device(model))).cpu()
        uv, mass = argmax_uv(logits, model.config.subpixel_radius)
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


def camera_pixels(uv_view: np.ndarray, z_world_m: np.ndarray, data: KeypointDataset, view: ViewSpec) -> np.ndarray:
    """View pixels (N, J, 2) -> the camera pixels of the same points (N, J, 2), frame by frame.

    A heightmap pixel is the world point (x, y) of its cell at height ``z_world_m`` (N, J) (the
    label's, so that only where the pixel points on the table is scored), projected with the camera
    each frame was seen with. Camera views are returned as they are.
    """
    if view.kind == "camera":
        return uv_view
    if data.camera_K is None or data.T_world_cam is None:
        raise ValueError("scoring a heightmap view in camera pixels needs the frames' cameras")
    from perception.geometry.camera import project
    from perception.geometry.heightmap import heightmap_uv_to_world_xy

    n, j = uv_view.shape[:2]
    xy = heightmap_uv_to_world_xy(uv_view.reshape(-1, 2), view.heightmap).reshape(n, j, 2)
    out = np.empty((n, j, 2))
    for i in range(n):
        world = np.concatenate([xy[i], np.asarray(z_world_m[i], np.float64)[:, None]], 1)
        out[i] = project(world, data.camera_K[i], data.T_world_cam[i])[0]
    return out


def in_camera_pixels(data: KeypointDataset, view: ViewSpec) -> KeypointDataset:
    """The dataset with its keypoint labels in the camera's pixels (the thesis's metric frame)."""
    if view.kind == "camera":
        return data
    from perception.geometry.camera import project

    uv = np.stack([project(data.keypoints_world_m[i], data.camera_K[i], data.T_world_cam[i])[0]
                   for i in range(len(data))]).astype(np.float32)
    return KeypointDataset(data.images_rgb, uv, data.labels, data.visible, data.groups, data.keypoint_names,
                           data.keypoints_world_m, data.camera_K, data.T_world_cam, data.gripper_opening)


def augment_batch(images: np.ndarray, kps: np.ndarray, visible: np.ndarray, rng: np.random.Generator,
                  view: ViewSpec, max_shift_px: int, max_rotation_deg: float = 180.0
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Augmented copies of a batch whose labels move with the pixels.

    Geometric, consistent with the camera: in a heightmap a rotation about the vertical
    (about the image centre, up to ``max_rotation_deg`` either way) plus a shift, both exact;
    in a camera image a small integer shift. Keypoints carried out of the image become
    invisible. Photometric, on rgb channels only: brightness, contrast and per-channel gain.
    """
    from perception.geometry.heightmap import rigid_transform_2d, transform_uv, warp_image

    images = images.copy()
    kps = kps.astype(np.float64).copy()
    visible = visible.copy()
    n, h, w, _ = images.shape
    for i in range(n):
        shift = rng.integers(-max_shift_px, max_shift_px + 1, size=2)
        angle = math.radians(rng.uniform(-max_rotation_deg, max_rotation_deg)) if view.kind == "heightmap" else 0.0
        A = rigid_transform_2d(angle, shift, ((w - 1) / 2.0, (h - 1) / 2.0))
        images[i] = warp_image(images[i], A, "nearest", 0.0).reshape(h, w, -1)
        kps[i] = transform_uv(kps[i], A)
    inside = (kps[..., 0] > -0.5) & (kps[..., 0] < w - 0.5) & (kps[..., 1] > -0.5) & (kps[..., 1] < h - 0.5)
    visible &= inside
    c0 = 0
    for c in view.channels:
        if c == "rgb":
            x = images[..., c0:c0 + 3].astype(np.float32)
            mean = x.mean(axis=(1, 2, 3), keepdims=True)
            contrast = rng.uniform(0.6, 1.4, (n, 1, 1, 1))
            gain = rng.uniform(0.5, 1.5, (n, 1, 1, 1)) * rng.uniform(0.8, 1.2, (n, 1, 1, 3))
            images[..., c0:c0 + 3] = np.clip(((x - mean) * contrast + mean) * gain, 0, 255).astype(np.uint8)
            c0 += 3
        else:
            c0 += 1
    return images, np.where(visible[..., None], kps, 0.0).astype(np.float32), visible


@dataclass
class TaskTrainResult:
    """A trained model and how it got there.

    Attributes:
        model: the kept weights (the best validated), eval mode.
        history: one entry per validation: step, training loss, score and each set's metrics.
        best_step: the step of the kept weights.
        best: the kept weights' metrics on the first validation set; best_by_set: on each.
        wall_s: training wall time, seconds (a resumed training's includes the time before its stop).
        resumed_from_step: the step of the state it was resumed from (0: it was not).
        stopped_at_step: the step ``patience`` stopped it at (0: it ran every step).
    """

    model: torch.nn.Module
    history: list[dict] = field(default_factory=list)
    best_step: int = 0
    best: TaskMetrics | None = None
    best_by_set: dict[str, TaskMetrics] = field(default_factory=dict)
    wall_s: float = 0.0
    resumed_from_step: int = 0
    stopped_at_step: int = 0


def _evaluate(model: torch.nn.Module, data: KeypointDataset, subtask_keypoints: list[list[int]],
              subtask_roles: list[list[int]] | None, view: ViewSpec) -> TaskMetrics:
    """The thesis's metrics on one validation set, in the camera's pixels."""
    cam = in_camera_pixels(data, view)
    if subtask_roles is not None:  # headless: roles stand for the active sub-task's keypoints
        role_uv = predict_roles(model, data.images_rgb)[0]
        if view.kind == "heightmap":
            kp = role_keypoints(data.labels, subtask_keypoints, subtask_roles, role_uv.shape[1])
            z = np.take_along_axis(data.keypoints_world_m[..., 2], np.where(kp >= 0, kp, 0), 1)
            role_uv = camera_pixels(role_uv, z, data, view)
        return role_metrics(role_uv, cam, subtask_keypoints, subtask_roles)
    grip = data.gripper_opening if model.config.gripper_input else None
    probs, uv, _mass = predict_frames(model, data.images_rgb, len(subtask_keypoints) + 1, gripper_opening=grip)
    if view.kind == "heightmap":
        uv = camera_pixels(uv, data.keypoints_world_m[..., 2], data, view)
    return task_metrics(probs, uv, cam, subtask_keypoints)
