"""From a decision's pixels to 3D targets: calibrated back-projection with depth."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hsim.world.task import Task
from perception.geometry.camera import CameraModel, ray_plane_point, sample_depth
from perception.policies.policy import Decision


@dataclass(frozen=True)
class Targets3D:
    """The 3D points of the keypoints one sub-task uses.

    Attributes:
        names: keypoint names.
        pos_world_m: (K, 3) world points, metres; NaN rows are invalid.
        valid: (K,) whether each point has a finite pixel and depth.
    """

    names: tuple[str, ...]
    pos_world_m: np.ndarray
    valid: np.ndarray

    def __getitem__(self, name: str) -> np.ndarray:
        return self.pos_world_m[self.names.index(name)]

    @property
    def all_valid(self) -> bool:
        return bool(self.valid.all())


def back_project_keypoints(decision: Decision, task: Task, camera: CameraModel, depth_m: np.ndarray,
                           names: tuple[str, ...] | None = None) -> Targets3D:
    """Back-project the pixels of ``names`` (default: the chosen sub-task's keypoints).

    Keypoints with a ``plane_z_m`` in the task (no surface at their pixel) meet
    that plane along their viewing ray; the others use the rendered depth, and
    those with ``below_surface_m`` then meet the plane that far below the
    surface depth found.

    A decision whose view already placed its keypoints in the world
    (``Decision.keypoints_world_m``, a heightmap: each a surface point, or a hole
    keypoint on its plane) is taken as it is, with the same conventions: a
    ``plane_z_m`` keypoint on its plane, one ``below_surface_m`` under its surface.
    """
    if names is None:
        if decision.subtask is None:
            return Targets3D((), np.zeros((0, 3)), np.zeros(0, dtype=bool))
        names = task.subtasks[decision.subtask].keypoints
    pts = np.full((len(names), 3), np.nan)
    for i, name in enumerate(names):
        kp = task.keypoints[task.keypoint_index(name)]
        if decision.keypoints_world_m is not None:
            p = np.array(decision.keypoints_world_m[task.keypoint_index(name)], dtype=np.float64)
            if kp.plane_z_m is not None:
                p[2] = kp.plane_z_m
            else:
                p[2] -= kp.below_surface_m
            pts[i] = p
            continue
        uv = decision.keypoints_uv[task.keypoint_index(name)][None]
        if not np.all(np.isfinite(uv)):
            continue
        if kp.plane_z_m is not None:
            pts[i] = ray_plane_point(uv, kp.plane_z_m, camera.K, camera.T_world_cam)[0]
        else:
            surface = camera.back_project(uv, sample_depth(depth_m, uv))[0]
            if kp.below_surface_m and np.all(np.isfinite(surface)):
                surface = ray_plane_point(uv, float(surface[2]) - kp.below_surface_m, camera.K, camera.T_world_cam)[0]
            pts[i] = surface
    valid = np.isfinite(pts).all(axis=1)
    return Targets3D(tuple(names), pts, valid)
