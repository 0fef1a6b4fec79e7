"""The oracle perception policy: ground truth through the same pixels as SEA Net.

It projects the simulator's keypoints through the *calibrated* camera model,
keeps only those the rendered segmentation shows, and picks the sub-task
from the task's progress. Its decisions are pixels, which the runner
back-projects with the rendered depth exactly as it does SEA Net's, so the
oracle separates perception errors from control errors without bypassing the
camera.
"""

from __future__ import annotations

import mujoco
import numpy as np

from hsim.keypoints import keypoint_body_ids, keypoint_visibility, keypoints_world
from hsim.scene import Scene
from perception.camera import CameraModel
from perception.policy import DONE, Decision, Observation

HELD_MIN_LIFT_M = 0.02  # an object this far above its resting height, next to the gripper, is held
HELD_MAX_GRIP_DIST_M = 0.12


def task_progress(scene: Scene, data: mujoco.MjData) -> dict[str, str]:
    """Each object's state: ``"on_target"``, ``"held"`` or ``"free"`` (from simulator state)."""
    task = scene.task
    grip = data.site_xpos[scene.site_id(task.robot.grip_site)]
    s = task.success
    targets = dict(s.pairs)
    out: dict[str, str] = {}
    for obj in task.objects:
        p = data.xpos[scene.body_id(obj.body)]
        t = data.xpos[scene.body_id(targets[obj.name])] if obj.name in targets else None
        on = (
            t is not None
            and abs(p[0] - t[0]) < s.xy_tolerance_m
            and abs(p[1] - t[1]) < s.xy_tolerance_m
            and p[2] < task.table_top_z_m + s.max_height_above_table_m
        )
        rest_z = obj.placement.reference_pos_m[2] + 0.01
        held = p[2] > rest_z + HELD_MIN_LIFT_M and np.linalg.norm(grip - p) < HELD_MAX_GRIP_DIST_M
        out[obj.name] = "on_target" if on else ("held" if held else "free")
    return out


def next_subtask(scene: Scene, progress: dict[str, str]) -> int | None:
    """The first sub-task whose object is not yet where it should be; None when all are."""
    for i, st in enumerate(scene.task.subtasks):
        state = progress[st.object]
        if state == "on_target":
            continue
        if st.primitive == "pick" and state == "free":
            return i
        if st.primitive == "place" and state == "held":
            return i
    return None


class OraclePolicy:
    """Ground-truth perception behind the :class:`~perception.policy.PerceptionPolicy` interface."""

    name = "oracle"

    def __init__(self, scene: Scene, data: mujoco.MjData, camera: CameraModel) -> None:
        self.scene = scene
        self.data = data
        self.camera = camera
        self._body_ids = keypoint_body_ids(scene.model, scene.task)
        self._windows = np.array([kp.visibility_window_px for kp in scene.task.keypoints])

    def decide(self, observation: Observation) -> Decision:
        if observation.segmentation_body is None:
            raise ValueError("the oracle needs the segmentation image to check visibility")
        task = self.scene.task
        uv, z = self.camera.project(keypoints_world(self.scene.model, self.data, task))
        visible = keypoint_visibility(uv, z, self._body_ids, observation.segmentation_body, self._windows)
        uv = np.where(visible[:, None], uv, np.nan)
        idx = next_subtask(self.scene, task_progress(self.scene, self.data))
        if idx is None:
            return Decision(subtask=None, subtask_name=DONE, keypoints_uv=uv,
                            keypoint_confidence=visible.astype(float), confidence=1.0)
        needed = [task.keypoint_index(k) for k in task.subtasks[idx].keypoints]
        confidence = 1.0 if bool(visible[needed].all()) else 0.0
        return Decision(subtask=idx, subtask_name=task.subtasks[idx].name, keypoints_uv=uv,
                        keypoint_confidence=visible.astype(float), confidence=confidence)
