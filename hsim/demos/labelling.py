"""Self-labelling of demonstrations, from the MCAP log alone.

For every demonstration frame (an image with a ``/hsim/label`` message at the
same timestamp):

- keypoint pixels: the logged keypoint world poses projected through the
  camera calibration logged in the same file, with the visibility flag the
  rendered segmentation gave;
- class: the frame's segment after cutting the demonstration at the changes
  of the (window-filtered) gripper state, the thesis's Algorithms 1 and 2
  (:mod:`perception.data.segmentation`): 0 = first sub-task, ..., S = done. The
  state is the fingers' measured opening (closed below
  :data:`perception.data.segmentation.CLOSED_OPENING_FRACTION` of fully open), not the command: a frame is a
  grasp's when the camera can see the fingers closing, so the frames on either
  side of a cut look different (cut at the command, the last frame of a pick
  and the first of its place both show open fingers round the handle).

The expert's own phases (``expert_phase`` events: a grasp that held, a
release on the peg) are read back only to measure how well the gripper-state
segmentation agrees with them.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hsim.demos.rerender import KinematicState, kinematic_states, state_at
from hsim.errors import HsimError
from hsim.log.messages import EventKind
from hsim.log.reader import EpisodeLog, read_episode
from hsim.world.task import Task
from perception.geometry.camera import CameraModel
from perception.data.keypoint_data import KeypointDataset
from perception.data.segmentation import agreement, gripper_closed, segment_labels

DEFAULT_WINDOW_S = 1.5  # gripper actuations shorter than this are noise (a missed grasp lasts ~0.8 s)


class NoDemonstrations(HsimError):
    """A demonstrations folder holds no usable demonstration."""


@dataclass(frozen=True)
class LabelledDemo:
    """One demonstration's frames and labels.

    Attributes:
        seed: the demonstration's seed.
        images_rgb: (T, H, W, 3) uint8.
        keypoints_uv: (T, K, 2) float32 pixels (projected ground truth).
        visible: (T, K) bool.
        labels: (T,) int64 segment class from the gripper state.
        expert_phase: (T,) int64 the expert's own phase (for the agreement figure only).
        t_s: (T,) simulation time of each frame.
        success: whether the demonstration succeeded.
        keypoints_world_m: (T, K, 3) the logged keypoint world positions, metres.
        states: T logged kinematic states, one per frame (what :mod:`hsim.demos.rerender` renders).
    """

    seed: int
    images_rgb: np.ndarray
    keypoints_uv: np.ndarray
    visible: np.ndarray
    labels: np.ndarray
    expert_phase: np.ndarray
    t_s: np.ndarray
    success: bool
    keypoints_world_m: np.ndarray
    states: tuple[KinematicState, ...]


def label_demo(path: str | Path, task: Task, window_s: float = DEFAULT_WINDOW_S,
               log: EpisodeLog | None = None) -> LabelledDemo:
    """Label one demonstration MCAP file (``log``: the file as already read, to read it once)."""
    log = read_episode(path) if log is None else log
    if not log.labels:
        raise NoDemonstrations(f"{path} has no /hsim/label messages: record it with `hsim collect`, not `hsim run`")
    if not log.calibrations or log.calibrations[0].T_world_cam is None:
        raise NoDemonstrations(f"{path} has no camera calibration with a camera pose")
    cal = log.calibrations[0]
    camera = CameraModel(K=cal.K, T_world_cam=cal.T_world_cam, width_px=cal.width, height_px=cal.height, name=cal.camera)
    names = list(task.keypoint_names)
    images = {round(r.t_s, 6): r for r in log.images if r.camera == cal.camera}
    kinematics = kinematic_states(log, task)
    frames, kp_uv, vis, closed, times, kp_world, states = [], [], [], [], [], [], []
    for lab in log.labels:
        img = images.get(round(lab.t_s, 6))
        state = state_at(kinematics, lab.t_s)
        if img is None or state is None:
            continue
        label = lab.message
        if list(label.keypoint_names) != names:
            raise NoDemonstrations(f"{path}: keypoints {label.keypoint_names} are not the task's {names}")
        uv, z = camera.project(np.asarray(label.keypoints_world_m, dtype=float))
        frames.append(img.rgb if img.rgb is not None else img.decode())
        kp_uv.append(uv.astype(np.float32))
        vis.append(np.asarray(label.visible, dtype=bool) & camera.in_image(uv) & (z > 0))
        closed.append(bool(gripper_closed(state.gripper_opening(task))))
        times.append(lab.t_s)
        kp_world.append(np.asarray(label.keypoints_world_m, dtype=np.float64))
        states.append(state)
    if not frames:
        raise NoDemonstrations(f"{path}: no image matches a /hsim/label timestamp")
    closed_flags = np.asarray(closed, dtype=bool)
    opened = np.flatnonzero(~closed_flags)
    closed_flags[:opened[0] if len(opened) else len(closed_flags)] = False  # still opening at the start: not a grasp
    t = np.asarray(times)
    rate_hz = 1.0 / float(np.median(np.diff(t))) if len(t) > 1 else 1.0
    window = max(1, int(round(window_s * rate_hz)))
    num_classes = len(task.subtasks) + 1
    labels = segment_labels(closed_flags.astype(np.int64), window, num_classes)
    boundaries = sorted(e.t_s for e in log.events if e.kind is EventKind.EXPERT_PHASE)
    expert = np.minimum(np.searchsorted(np.asarray(boundaries), t, side="right"), num_classes - 1)
    kp = np.stack(kp_uv)
    visible = np.stack(vis)
    kp[~visible] = 0.0  # invisible keypoints carry no label
    return LabelledDemo(seed=log.outcome.seed if log.outcome else -1, images_rgb=np.stack(frames),
                        keypoints_uv=kp, visible=visible, labels=labels, expert_phase=expert.astype(np.int64),
                        t_s=t, success=bool(log.outcome and log.outcome.success),
                        keypoints_world_m=np.stack(kp_world), states=tuple(states))


def demo_files(demos_dir: str | Path) -> list[Path]:
    demos_dir = Path(demos_dir)
    if not demos_dir.is_dir():
        raise NoDemonstrations(f"demonstrations folder {demos_dir} does not exist (record some with `hsim collect`)")
    files = sorted(demos_dir.glob("episode_*.mcap"), key=lambda p: int(p.stem.split("_")[1]))
    if not files:
        raise NoDemonstrations(f"{demos_dir} holds no episode_*.mcap files (record some with `hsim collect`)")
    return files


def to_dataset(demos: list[LabelledDemo], task: Task) -> KeypointDataset:
    """Stack demonstrations into one dataset; ``groups`` holds each frame's demonstration seed."""
    return KeypointDataset(
        images_rgb=np.concatenate([d.images_rgb for d in demos]),
        keypoints_uv=np.concatenate([d.keypoints_uv for d in demos]),
        labels=np.concatenate([d.labels for d in demos]),
        visible=np.concatenate([d.visible for d in demos]),
        groups=np.concatenate([np.full(len(d.labels), d.seed, dtype=np.int64) for d in demos]),
        keypoint_names=task.keypoint_names,
        gripper_opening=np.concatenate([[s.gripper_opening(task) for s in d.states] for d in demos]).astype(np.float32),
    )


def label_report(demos: list[LabelledDemo]) -> dict[str, float]:
    labels = np.concatenate([d.labels for d in demos])
    expert = np.concatenate([d.expert_phase for d in demos])
    return {
        "demonstrations": len(demos),
        "frames": int(len(labels)),
        "segmentation_agreement": agreement(labels, expert),
        "visible_fraction": float(np.concatenate([d.visible for d in demos]).mean()),
        "frames_per_class": np.bincount(labels).tolist(),
    }
