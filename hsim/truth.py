"""Ground truth read from the simulator: keypoint positions, their visibility, object states.

The oracle projects the keypoints through the camera model, demonstrations log
them for the labeller, and the diagnosis compares decisions with them; the
success rule judges the object positions. The controllers and the learned
policies never read any of it.
"""

from __future__ import annotations

import mujoco
import numpy as np

from hsim.actions.base import ObjectState
from hsim.success.base import WorldPoints
from hsim.task import KeypointSpec, Task
from perception.rigid_keypoints import RigidPair

HELD_MIN_LIFT_M = 0.02  # an object this far above its resting height, next to the gripper, is held
HELD_MAX_GRIP_DIST_M = 0.12


def keypoint_pos_world(model: mujoco.MjModel, data: mujoco.MjData, kp: KeypointSpec) -> np.ndarray:
    """(3,) world position of one keypoint, metres."""
    if kp.site is not None:
        sid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, kp.site)
        return np.array(data.site_xpos[sid], dtype=np.float64)
    bid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, kp.body)
    R = np.asarray(data.xmat[bid]).reshape(3, 3)
    return np.asarray(data.xpos[bid]) + R @ np.asarray(kp.offset_m)


def keypoints_world(model: mujoco.MjModel, data: mujoco.MjData, task: Task) -> np.ndarray:
    """(K, 3) world positions of every task keypoint, in the task's keypoint order."""
    return np.stack([keypoint_pos_world(model, data, kp) for kp in task.keypoints])


def rigid_keypoint_pairs(model: mujoco.MjModel, task: Task) -> tuple[RigidPair, ...]:
    """Every two keypoints that name the same body, with their distance in the compiled scene
    (measured at the model's reference pose; a rigid body keeps it in every pose)."""
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    points = keypoints_world(model, data, task)
    pairs = []
    for a, ka in enumerate(task.keypoints):
        for b in range(a + 1, len(task.keypoints)):
            distance = float(np.linalg.norm(points[a] - points[b]))
            if task.keypoints[b].body == ka.body and distance > 1e-3:
                pairs.append(RigidPair(a, b, distance))
    return tuple(pairs)


def keypoint_body_ids(model: mujoco.MjModel, task: Task) -> np.ndarray:
    """(K,) body id each keypoint belongs to (for visibility checks against segmentation)."""
    return np.array([mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, kp.body) for kp in task.keypoints])


def keypoint_visibility(
    pixels_uv: np.ndarray,
    depth_cam_m: np.ndarray,
    body_ids: np.ndarray,
    segmentation_body: np.ndarray,
    window_px: np.ndarray | int = 1,
) -> np.ndarray:
    """Which projected keypoints the camera actually sees.

    A keypoint is visible when it projects inside the image, in front of the
    camera, and the rendered segmentation shows its own body within
    ``window_px`` of its pixel (a keypoint behind the arm shows the arm).

    Args:
        pixels_uv: (K, 2) projected pixels.
        depth_cam_m: (K,) keypoint depth in the camera frame, metres.
        body_ids: (K,) body id of each keypoint.
        segmentation_body: (H, W) body id per pixel.
        window_px: scalar or (K,) half-size of the search window per keypoint.
    Returns:
        (K,) bool.
    """
    h, w = segmentation_body.shape
    out = np.zeros(len(pixels_uv), dtype=bool)
    windows = np.broadcast_to(np.asarray(window_px, dtype=np.int64), (len(pixels_uv),))
    for i, ((u, v), z, b, win) in enumerate(zip(pixels_uv, depth_cam_m, body_ids, windows)):
        if not (np.isfinite(u) and np.isfinite(v)) or z <= 0:
            continue
        c, r = int(round(u)), int(round(v))
        if not (0 <= c < w and 0 <= r < h):
            continue
        window = segmentation_body[max(r - win, 0) : r + win + 1, max(c - win, 0) : c + win + 1]
        out[i] = bool(np.any(window == b))
    return out


def _body_pos(model: mujoco.MjModel, data: mujoco.MjData, body: str) -> np.ndarray:
    return data.xpos[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, body)].copy()


def world_points(model: mujoco.MjModel, data: mujoco.MjData, task: Task) -> WorldPoints:
    """What the task's success rule reads, from the simulator's current state."""
    sid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, task.robot.grip_site)
    return WorldPoints(objects={o.name: _body_pos(model, data, o.body) for o in task.objects},
                       bodies={b: _body_pos(model, data, b) for b in task.success.target_bodies},
                       grip_world_m=data.site_xpos[sid].copy())


def object_states(model: mujoco.MjModel, data: mujoco.MjData, task: Task) -> dict[str, ObjectState]:
    """Each object's state in the world: placed (the success rule's test without the gripper term),
    held (lifted off its resting height next to the gripper) or free."""
    world = world_points(model, data, task)
    placed = task.success.placed(world, task.table_top_z_m)
    out: dict[str, ObjectState] = {}
    for obj in task.objects:
        p = world.objects[obj.name]
        rest_z = obj.placement.reference_pos_m[2] + 0.01
        held = p[2] > rest_z + HELD_MIN_LIFT_M and np.linalg.norm(world.grip_world_m - p) < HELD_MAX_GRIP_DIST_M
        out[obj.name] = (ObjectState.PLACED if placed.get(obj.name) else
                         ObjectState.HELD if held else ObjectState.FREE)
    return out


def task_success(model: mujoco.MjModel, data: mujoco.MjData, task: Task) -> bool:
    """The task's success rule on the simulator's current state."""
    return all(task.success.judge(world_points(model, data, task), task.table_top_z_m).values())
