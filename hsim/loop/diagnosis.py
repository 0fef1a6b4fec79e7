"""Why an episode failed, told after the fact from ground truth (it never steers the loop).

Every decision is compared with the simulator's truth (:func:`check_decision`:
was the sub-task the one the task's order asks for, how far off were the
keypoints it used?). When an action fails, :func:`diagnose` names the
perception error behind it, if the last decision had one: a wrong sub-task
(``class_wrong``) or a keypoint more than :data:`KEYPOINT_OFF_PX` off
(``keypoint_off``); otherwise the action's own kind stands.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from hsim.failures import Failure, FailureKind
from hsim.actions.order import next_subtask
from hsim.world.task import Task
from hsim.world.truth import keypoints_world, object_states, world_points
from perception.geometry.camera import CameraModel
from perception.policies.policy import DONE, Decision

KEYPOINT_OFF_PX = 3.0

#: kinds that already name their cause: a diagnosis leaves them as they are
_SELF_EXPLAINED = {FailureKind.TIMEOUT, FailureKind.UNSURE_PERCEPTION, FailureKind.CLASS_WRONG,
                   FailureKind.SIMULATION_NAN, FailureKind.PARK_FAILED}


@dataclass(frozen=True)
class DecisionCheck:
    """A decision against ground truth.

    Attributes:
        class_ok: the sub-task was the one the task's order asks for in the true state.
        true_subtask: that sub-task's index, or None (done).
        max_px_err: the largest pixel error of the chosen sub-task's keypoints (NaN if none was known).
    """

    class_ok: bool
    true_subtask: int | None
    max_px_err: float


def check_decision(model: mujoco.MjModel, data: mujoco.MjData, task: Task, camera: CameraModel,
                   decision: Decision) -> DecisionCheck:
    """Compare a decision with ground truth: was the sub-task right, how far off were its pixels?"""
    truth = next_subtask(task, object_states(model, data, task))
    err = 0.0
    if decision.subtask is not None:
        uv_true, _ = camera.project(keypoints_world(model, data, task))
        idx = [task.keypoint_index(k) for k in task.subtasks[decision.subtask].keypoints]
        e = np.linalg.norm(decision.keypoints_uv[idx] - uv_true[idx], axis=1)
        err = float(np.nanmax(e)) if np.isfinite(e).any() else float("nan")
    return DecisionCheck(class_ok=truth == decision.subtask, true_subtask=truth, max_px_err=err)


def diagnose(failure: Failure, check: DecisionCheck | None, task: Task) -> Failure:
    """The failure re-labelled with the perception error of the last decision, where there was one."""
    if check is None or failure.kind in _SELF_EXPLAINED:
        return failure
    if not check.class_ok:
        truth = DONE if check.true_subtask is None else task.subtasks[check.true_subtask].name
        return failure.caused(FailureKind.CLASS_WRONG, f"perception class wrong (should be {truth})")
    if check.max_px_err > KEYPOINT_OFF_PX:
        return failure.caused(FailureKind.KEYPOINT_OFF, f"keypoint off by {check.max_px_err:.1f} px")
    return failure


def unmet_at_end(model: mujoco.MjModel, data: mujoco.MjData, task: Task) -> Failure:
    """Why an episode that ran to its end did not succeed (from the final state)."""
    judged = task.success.judge(world_points(model, data, task), task.table_top_z_m)
    missing = [o for o, ok in judged.items() if not ok]
    return Failure(FailureKind.NOT_ON_TARGET, f"{', '.join(missing)} not on target at the end")
