"""What the loop draws on the 3D scene topic (:mod:`hsim.log.scene3d`): the table and the target bodies
from the model's geoms, a decision's back-projected targets, a primitive's planned path and a pick's grasp.

Pure functions of the model, the task and the loop's own values; names come from the task data.
"""

from __future__ import annotations

import mujoco
import numpy as np

from controllers.primitives import PrimitiveResult
from hsim.log.scene3d import Axes, Drawing, Label, Polyline, Shape
from hsim.log.writer import WORLD_FRAME, quat_wxyz_from_matrix
from hsim.world.targets import Targets3D
from hsim.world.task import Task

TABLE_RGBA = (0.55, 0.45, 0.35, 0.65)
TARGET_BODY_RGBA = (0.62, 0.62, 0.66, 0.9)
TARGET_POINT_RGBA = (1.0, 0.55, 0.0, 1.0)
PATH_RGBA = (0.2, 0.62, 1.0, 1.0)
FAILED_PATH_RGBA = (1.0, 0.2, 0.2, 1.0)
TARGET_SPHERE_M = 0.015
_KINDS = {int(mujoco.mjtGeom.mjGEOM_BOX): "cube", int(mujoco.mjtGeom.mjGEOM_CYLINDER): "cylinder",
          int(mujoco.mjtGeom.mjGEOM_SPHERE): "sphere"}


def _geom_extents_m(kind: str, size: np.ndarray) -> np.ndarray:
    """Full extents (3,) of a MuJoCo geom of half-sizes ``size`` (box: half extents; cylinder: radius, half
    height; sphere: radius)."""
    if kind == "cube":
        return 2.0 * size[:3]
    if kind == "cylinder":
        return np.array([2 * size[0], 2 * size[0], 2 * size[1]])
    return np.full(3, 2 * size[0])


def body_shapes(model: mujoco.MjModel, body_id: int, rgba: tuple[float, float, float, float],
                data: mujoco.MjData | None = None) -> tuple[Shape, ...]:
    """The box, cylinder and sphere geoms of a body as shapes, each geom drawn once (a visual and a collision
    geom of the same shape and place are one): in the body's frame, or in the world with ``data``'s poses."""
    shapes, seen = [], set()
    for g in np.flatnonzero(model.geom_bodyid == body_id):
        kind = _KINDS.get(int(model.geom_type[g]))
        if kind is None:
            continue
        if data is None:
            pos, quat = model.geom_pos[g].copy(), model.geom_quat[g].copy()
        else:
            pos, quat = data.geom_xpos[g].copy(), quat_wxyz_from_matrix(data.geom_xmat[g].reshape(3, 3))
        extents = _geom_extents_m(kind, model.geom_size[g])
        key = (kind, *np.round(extents, 5), *np.round(pos, 5), *np.round(quat, 5))
        if key in seen:
            continue
        seen.add(key)
        shapes.append(Shape(kind, pos, quat, extents, rgba))
    return tuple(shapes)


def static_drawings(model: mujoco.MjModel, data: mujoco.MjData, task: Task) -> list[Drawing]:
    """The table (world frame, where it stands in ``data``) and each target body in its own ``/tf`` frame."""
    table = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, task.table_body)
    out = [Drawing(f"static/{task.table_body}", WORLD_FRAME, body_shapes(model, table, TABLE_RGBA, data))]
    for body in task.success.target_bodies:
        bid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, body)
        out.append(Drawing(f"static/{body}", body, body_shapes(model, bid, TARGET_BODY_RGBA), frame_locked=True))
    return out


def targets_drawing(targets: Targets3D, subtask_name: str) -> Drawing:
    """The decision's back-projected keypoints (valid ones) as spheres with their names."""
    shapes, labels = [], []
    for name, p, ok in zip(targets.names, targets.pos_world_m, targets.valid):
        if not ok:
            continue
        shapes.append(Shape("sphere", p.copy(), np.array([1.0, 0, 0, 0]), np.full(3, TARGET_SPHERE_M),
                            TARGET_POINT_RGBA))
        labels.append(Label(p + np.array([0.0, 0.0, 0.025]), name, TARGET_POINT_RGBA))
    return Drawing("targets", WORLD_FRAME, tuple(shapes), labels=tuple(labels), metadata={"sub_task": subtask_name})


def primitive_drawings(index: int, name: str, start_world_m: np.ndarray, res: PrimitiveResult) -> list[Drawing]:
    """Primitive ``index``'s planned grip-site path (its start, then its IK waypoints in order) and, for one
    that checked a grasp, the grasp pose (its lowest waypoint)."""
    ik = [r for r in res.ik if np.all(np.isfinite(r.target_pos_world_m))]
    if not ik:
        return []
    points = np.vstack([np.asarray(start_world_m, dtype=float)[None], *[r.target_pos_world_m[None] for r in ik]])
    out = [Drawing(f"path/{index}", WORLD_FRAME,
                   lines=(Polyline(points, PATH_RGBA if res.success else FAILED_PATH_RGBA),),
                   labels=(Label(points[-1] + np.array([0.0, 0.0, 0.02]), f"{index}: {name}", PATH_RGBA),),
                   metadata={"primitive": name, "success": str(bool(res.success)).lower()})]
    if res.grasp_state is not None:
        low = min(ik, key=lambda r: float(r.target_pos_world_m[2]))
        out.append(Drawing("grasp", WORLD_FRAME, axes=(Axes(low.target_pos_world_m.copy(),
                                                            quat_wxyz_from_matrix(low.target_R_world_grip)),),
                           metadata={"primitive": name, "index": str(index)}))
    return out
