"""Ground truth read from the simulator: keypoint positions, their visibility, object states.

The oracle projects the keypoints through the camera model, demonstrations log
them for the labeller, and the diagnosis compares decisions with them; the
success rule judges the object positions. The controllers, the actions and
the learned policies never read any of it: they hold a
:class:`controllers.RobotIO` (the robot's own sensors) and an observation
(the camera frame), which have no way to it (``tests/test_sensor_boundary.py``).
"""

from __future__ import annotations

import mujoco
import numpy as np

from hsim.success.base import WorldPoints
from hsim.world.task import KeypointSpec, ObjectState, Task
from perception.geometry.fixture_fit import FixtureTop, TopShape
from perception.geometry.rigid_keypoints import ApartPair, RigidPair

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


def fixture_apart_pairs(model: mujoco.MjModel, task: Task) -> tuple[ApartPair, ...]:
    """Every two keypoints on two different fixtures, with their least distance: the task's least fixture
    distance less each keypoint's horizontal offset from its fixture's origin (measured on the compiled
    scene; none where that leaves nothing, or the task has one fixture or none)."""
    fixture_bodies = {f.body for f in task.fixtures}
    if len(fixture_bodies) < 2 or task.min_fixture_distance_m <= 0:
        return ()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    points = keypoints_world(model, data, task)
    reach = {}
    for k, kp in enumerate(task.keypoints):
        if kp.body in fixture_bodies:
            bid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, kp.body)
            reach[k] = float(np.linalg.norm(points[k][:2] - data.xpos[bid][:2]))
    pairs = []
    for a in sorted(reach):
        for b in sorted(reach):
            least = task.min_fixture_distance_m - reach[a] - reach[b]
            if b > a and task.keypoints[a].body != task.keypoints[b].body and least > 0:
                pairs.append(ApartPair(a, b, least))
    return tuple(pairs)


def fixture_tops(model: mujoco.MjModel, task: Task) -> tuple[FixtureTop, ...]:
    """Each fixture whose collision geom is a square box or a cylinder and that has a keypoint at the centre
    of its top face: that keypoint, the face's shape and height, and the fixture's other keypoints on the
    face (measured on the compiled scene, at its reference pose)."""
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    points = keypoints_world(model, data, task)
    out = []
    for f in task.fixtures:
        bid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, f.body)
        geoms = [g for g in range(model.ngeom) if model.geom_bodyid[g] == bid and model.geom_contype[g]]
        if len(geoms) != 1:
            continue
        g = geoms[0]
        size, kind = model.geom_size[g], int(model.geom_type[g])
        if kind == mujoco.mjtGeom.mjGEOM_BOX and abs(size[0] - size[1]) < 1e-6:
            shape_kind, half, height = "box", float(size[0]), float(size[2])
        elif kind == mujoco.mjtGeom.mjGEOM_CYLINDER:
            shape_kind, half, height = "disc", float(size[0]), float(size[1])
        else:
            continue
        top_z = float(data.geom_xpos[g][2]) + height
        R = np.asarray(data.xmat[bid]).reshape(3, 3)
        mine = [k for k, kp in enumerate(task.keypoints) if kp.body == f.body and abs(points[k][2] - top_z) < 1e-3]
        centre = [k for k in mine if np.linalg.norm(points[k][:2] - data.geom_xpos[g][:2]) < 1e-3]
        if not centre:
            continue
        on_face = tuple((k, tuple(float(v) for v in (R.T @ (points[k] - points[centre[0]]))[:2]))
                        for k in mine if k != centre[0])
        out.append(FixtureTop(centre[0], TopShape(shape_kind, half, top_z), on_face))
    return tuple(out)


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


def contact_pairs(model: mujoco.MjModel, data: mujoco.MjData) -> frozenset[tuple[str, str]]:
    """The body-name pairs (each sorted) of every contact MuJoCo lists in ``data`` (after a forward or step)."""
    bodies = model.geom_bodyid[data.contact.geom[:data.ncon]]
    names = [model.body(int(b)).name for b in range(model.nbody)]
    return frozenset((min(names[a], names[b]), max(names[a], names[b])) for a, b in bodies)


def world_points(model: mujoco.MjModel, data: mujoco.MjData, task: Task) -> WorldPoints:
    """What the task's success rule reads, from the simulator's current state."""
    sid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, task.robot.grip_site)
    return WorldPoints(objects={o.name: _body_pos(model, data, o.body) for o in task.objects},
                       bodies={b: _body_pos(model, data, b) for b in task.success.target_bodies},
                       grip_world_m=data.site_xpos[sid].copy(),
                       contacts=contact_pairs(model, data) if task.success.needs_contacts else frozenset(),
                       object_bodies={o.name: o.body for o in task.objects},
                       finger_bodies=tuple(task.robot.finger_bodies))


def object_states(model: mujoco.MjModel, data: mujoco.MjData, task: Task) -> dict[str, ObjectState]:
    """Each object's state in the world: placed (the success rule's test without the gripper term),
    held (lifted off its resting height next to the gripper) or free."""
    world = world_points(model, data, task)
    placed = task.success.placed(world, task.table_top_z_m)
    out: dict[str, ObjectState] = {}
    for obj in task.objects:
        p = world.objects[obj.name]
        rest_z = obj.placement.resting_z_m
        held = p[2] > rest_z + HELD_MIN_LIFT_M and np.linalg.norm(world.grip_world_m - p) < HELD_MAX_GRIP_DIST_M
        out[obj.name] = (ObjectState.PLACED if placed.get(obj.name) else
                         ObjectState.HELD if held else ObjectState.FREE)
    return out


def task_success(model: mujoco.MjModel, data: mujoco.MjData, task: Task) -> bool:
    """The task's success rule on the simulator's current state."""
    return all(task.success.judge(world_points(model, data, task), task.table_top_z_m).values())
