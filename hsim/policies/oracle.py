"""The oracle perception policy: ground truth through the same pixels as SEA Net.

It projects the simulator's keypoints through the *calibrated* camera model,
keeps only those the rendered segmentation shows, and picks the sub-task
with the task's order rule (:mod:`hsim.actions.order`) on the simulator's
object states. Its decisions are pixels, which the loop back-projects with
the rendered depth exactly as it does SEA Net's, so the oracle separates
perception errors from control errors without bypassing the camera.
"""

from __future__ import annotations

from typing import ClassVar

import mujoco
import numpy as np

from hsim.actions.order import next_subtask
from hsim.scene import Scene
from hsim.world.truth import keypoint_body_ids, keypoint_visibility, keypoints_world, object_states
from perception.geometry.camera import CameraModel
from perception.policies.policy import DONE, Decision, Observation


class OraclePolicy:
    """Ground-truth perception behind the :class:`~perception.policies.policy.PerceptionPolicy` interface.

    Bound to one episode's state (``data``); it reads the segmentation image to
    know which keypoints the camera sees.
    """

    name: ClassVar[str] = "oracle"
    needs_segmentation: ClassVar[bool] = True
    needs_rgb: ClassVar[bool] = False  # keypoints through the depth image and the segmentation

    def __init__(self, scene: Scene, data: mujoco.MjData, camera: CameraModel) -> None:
        self.scene = scene
        self.data = data
        self.camera = camera
        self._body_ids = keypoint_body_ids(scene.model, scene.task)
        self._windows = np.array([kp.visibility_window_px for kp in scene.task.keypoints])

    def decide(self, observation: Observation) -> Decision:
        if observation.segmentation_body is None:
            raise ValueError("the oracle needs the segmentation image to check visibility")
        model, task = self.scene.model, self.scene.task
        uv, z = self.camera.project(keypoints_world(model, self.data, task))
        visible = keypoint_visibility(uv, z, self._body_ids, observation.segmentation_body, self._windows)
        uv = np.where(visible[:, None], uv, np.nan)
        idx = next_subtask(task, object_states(model, self.data, task))
        if idx is None:
            return Decision(subtask=None, subtask_name=DONE, keypoints_uv=uv,
                            keypoint_confidence=visible.astype(float), confidence=1.0)
        needed = [task.keypoint_index(k) for k in task.subtasks[idx].keypoints]
        confidence = 1.0 if bool(visible[needed].all()) else 0.0
        return Decision(subtask=idx, subtask_name=task.subtasks[idx].name, keypoints_uv=uv,
                        keypoint_confidence=visible.astype(float), confidence=confidence)
