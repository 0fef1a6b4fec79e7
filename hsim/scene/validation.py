"""Whether a task can run in its scene: the one place a task is checked beyond its own file's fields.

:func:`validate_task` runs when a scene loads (:func:`hsim.scene.load`), after the task file was parsed
(:mod:`hsim.world.task` checks each field's type and range): every sub-task names a primitive of the action table
with as many keypoints as it takes, and every body, site, joint, actuator and camera the task names is in
the compiled model, the objects on free joints, the parking posture within the joints' ranges. A failure is
one :class:`~hsim.errors.InvalidTask` (or :class:`~hsim.errors.CameraNotFound`) line naming the file.
"""

from __future__ import annotations

import math
from pathlib import Path

import mujoco

from hsim.actions import ACTIONS
from hsim.errors import CameraNotFound, InvalidTask
from hsim.world.task import Task


def validate_task(task: Task, model: mujoco.MjModel, scene_path: Path) -> None:
    """Raise InvalidTask / CameraNotFound unless ``task`` can run in ``model`` (see the module's docstring)."""
    check_task(task)
    check_names(model, task, scene_path)


def check_task(task: Task) -> None:
    """Every sub-task names a known primitive with as many keypoints as it takes, and a target offset only
    where the primitive takes one (InvalidTask otherwise)."""
    for st in task.subtasks:
        if st.primitive not in ACTIONS:
            raise InvalidTask(f"{task.source}: sub-task {st.name!r}: primitive {st.primitive!r} is not one of "
                              f"{sorted(ACTIONS)}")
        need = ACTIONS[st.primitive].keypoints
        extra = ACTIONS[st.primitive].optional_keypoints
        if not need <= len(st.keypoints) <= need + extra:
            takes = f"{need}" if not extra else f"{need} to {need + extra}"
            raise InvalidTask(f"{task.source}: sub-task {st.name!r}: primitive {st.primitive!r} takes {takes} "
                              f"keypoints, got {len(st.keypoints)}")
        if any(st.target_offset_m) and not ACTIONS[st.primitive].takes_target_offset:
            raise InvalidTask(f"{task.source}: sub-task {st.name!r}: primitive {st.primitive!r} acts at its "
                              f"keypoint and takes no target_offset_m")


def check_names(model: mujoco.MjModel, task: Task, scene_path: Path) -> None:
    def has(obj: mujoco.mjtObj, name: str) -> bool:
        return isinstance(name, str) and mujoco.mj_name2id(model, obj, name) >= 0

    if not has(mujoco.mjtObj.mjOBJ_CAMERA, task.camera.name):
        cams = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_CAMERA, i) for i in range(model.ncam)]
        raise CameraNotFound(
            f"{scene_path}: no camera {task.camera.name!r}, which the task's perception uses "
            f"(cameras in the scene: {cams}); add it to the MJCF or change 'camera' in {task.source}"
        )
    checks: list[tuple[mujoco.mjtObj, str, list[str]]] = [
        (mujoco.mjtObj.mjOBJ_BODY, "body", task.body_names()),
        (mujoco.mjtObj.mjOBJ_SITE, "site", [task.robot.grip_site] + [k.site for k in task.keypoints if k.site]),
        (mujoco.mjtObj.mjOBJ_JOINT, "joint", [*task.robot.arm_joints, *task.robot.gripper_joints] + [o.joint for o in task.objects]),
        (mujoco.mjtObj.mjOBJ_ACTUATOR, "actuator", [*task.robot.arm_actuators, *task.robot.gripper_actuators]),
    ]
    for obj, kind, names in checks:
        for name in names:
            if not has(obj, name):
                raise InvalidTask(f"{task.source}: names {kind} {name!r}, which {scene_path} does not have")
    for o in task.objects:
        jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, o.joint)
        if model.jnt_type[jid] != mujoco.mjtJoint.mjJNT_FREE:
            raise InvalidTask(f"{task.source}: object {o.name!r} joint {o.joint!r} is not a free joint")
    for name, q in zip(task.robot.arm_joints, task.robot.init_qpos):
        jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)
        lo, hi = model.jnt_range[jid]
        if not math.isfinite(q) or (model.jnt_limited[jid] and not lo <= q <= hi):
            raise InvalidTask(f"{task.source}: init_qpos {q!r} of joint {name!r} is outside its range "
                              f"[{lo:.4g}, {hi:.4g}] rad")


__all__ = ["check_names", "check_task", "validate_task"]
