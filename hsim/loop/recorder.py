"""What an episode writes to its log: one object that records, so that the loop only tells it what happened.

:class:`EpisodeRecorder` holds the episode's MCAP logger (None: the episode is not logged, and every call
here is a no-op but the gripper's own book-keeping) and writes: the camera's calibration and the static 3D
scene at the start, ``/tf`` and ``/joint_states`` at their rate, the camera stream, each decision (its
frame, depth, pixels, 3D targets and overlay), each primitive's start, end and planned path, the
``/hsim/event`` messages, and, for a demonstration, ground-truth labels beside its frames. It reads the
simulator only to log it (the loop never learns from it).
"""

from __future__ import annotations

from typing import Any

import mujoco
import numpy as np

from controllers import BoundRobot, PrimitiveResult, RobotIO, WristWrench
from hsim.log.messages import DecisionMessage, EventKind, EventMessage, LabelMessage, WristMessage
from hsim.log.writer import quat_wxyz_from_matrix
from hsim.loop.drawings import primitive_drawings, static_drawings, targets_drawing
from hsim.world.render import CameraRenderer
from hsim.scene import Scene
from hsim.world.targets import Targets3D
from hsim.world.truth import keypoint_body_ids, keypoint_visibility, keypoints_world
from perception.geometry.camera import CameraModel
from perception.policies.policy import Decision, Observation


def refresh_kinematics(model: mujoco.MjModel, data: mujoco.MjData) -> None:
    """World poses (bodies, geoms, sites, cameras, lights) of the current joint positions.

    After ``mj_step`` they are those of the step's start, one step behind ``qpos``; a frame
    rendered then would not be the frame of the logged joint states. Recomputing them changes
    no physics (the next step recomputes them from ``qpos`` anyway).
    """
    mujoco.mj_kinematics(model, data)
    mujoco.mj_comPos(model, data)
    mujoco.mj_camlight(model, data)


#: ``/hsim/wrist`` values are rounded to 0.1 mN and 0.1 mN m (a real wrist sensor resolves ~10 mN): the topic
#: takes 5 % of a nut assembly log (70 KB of 20 s), not 13 % (207 KB) at full precision.
WRIST_DECIMALS = 4


def _rounded(values: np.ndarray) -> list[float]:
    return [round(float(x), WRIST_DECIMALS) for x in values]


class EpisodeRecorder:
    """The log of one episode (see the module's docstring).

    Args:
        scene: the compiled scene; ``data`` its episode's state.
        robot: the arm bound to the model; ``camera`` the perception camera, ``renderer`` its frames.
        demo_labels: log ground-truth labels with the stream's frames (a demonstration).
    """

    def __init__(self, scene: Scene, data: mujoco.MjData, robot: BoundRobot, camera: CameraModel,
                 renderer: CameraRenderer, demo_labels: bool) -> None:
        self.model, self.data, self.task = scene.model, data, scene.task
        self.robot, self.camera, self.renderer = robot, camera, renderer
        self.demo_labels = demo_labels
        self.logger: Any = None
        self.target_world: np.ndarray | None = None
        """The current primitive's target, drawn in ``/tf`` as ``target``."""
        self.gripper_closed = False
        self.last_gripper_change_t = 0.0
        self._expert_phase = 0
        task = self.task
        self._pose_bodies = [(b, scene.body_id(b)) for b in dict.fromkeys(
            [o.body for o in task.objects] + list(task.success.target_bodies) + [f.body for f in task.fixtures])]
        self._grip_site = scene.site_id(task.robot.grip_site)
        self._joint_names = [*task.robot.arm_joints, *task.robot.gripper_joints]
        self._joint_qadr = np.array([scene.joint_qpos_adr(j) for j in self._joint_names])
        self._joint_vadr = np.array([scene.joint_dof_adr(j) for j in self._joint_names])
        self._io = RobotIO(robot, data)  # the wrist sensor, read as the controllers read it
        self._wrench = WristWrench(robot) if self._io.has_wrist_sensor else None

    @property
    def active(self) -> bool:
        """Whether the episode is logged."""
        return self.logger is not None

    def start(self, logger: Any) -> None:
        """Log through ``logger`` from now on; its first messages: the camera's calibration and the static 3D
        scene (table, target bodies)."""
        self.logger = logger
        cam = self.camera
        logger.log_calibration(0.0, cam.name, cam.K, cam.width_px, cam.height_px, cam.T_world_cam)
        logger.log_scene(0.0, static_drawings(self.model, self.data, self.task))

    # -- the state -----------------------------------------------------------------------
    def _poses(self) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        d = self.data
        poses = {"ee": (d.site_xpos[self._grip_site].copy(), quat_wxyz_from_matrix(d.site_xmat[self._grip_site]))}
        for b, bid in self._pose_bodies:
            poses[b] = (d.xpos[bid].copy(), d.xquat[bid].copy())
        if self.target_world is not None:
            poses["target"] = (self.target_world.copy(), np.array([1.0, 0.0, 0.0, 0.0]))
        return poses

    def log_state(self) -> None:
        """``/tf``, ``/joint_states`` and (a robot with a wrist sensor) ``/hsim/wrist`` of the current state."""
        d, t = self.data, float(self.data.time)
        self.logger.log_transforms(t, self._poses())
        efforts = np.concatenate([d.actuator_force[self.robot.arm_actuator_ids],
                                  np.zeros(len(self.task.robot.gripper_joints))])
        self.logger.log_joint_states(t, self._joint_names, d.qpos[self._joint_qadr], d.qvel[self._joint_vadr], efforts)
        if self._wrench is not None:
            io = self._io
            f_world, t_site = self._wrench(io)
            self.logger.log_wrist(t, WristMessage(
                site=self._wrench.site_name, force_N=_rounded(io.wrist_force_N()),
                torque_Nm=_rounded(io.wrist_torque_Nm()), external_force_world_N=_rounded(f_world),
                external_torque_site_Nm=_rounded(t_site)))

    def step(self) -> None:
        """After a control step: the gripper's command book-kept, and whatever of the stream is due logged."""
        data = self.data
        t = float(data.time)
        closed = bool(data.ctrl[self.robot.gripper_actuator_ids[0]] < 0.5 * self.robot.open_ctrl[0])
        if closed != self.gripper_closed:
            self.gripper_closed = closed
            self.last_gripper_change_t = t
        if self.logger is None:
            return
        state_due, image_due = self.logger.due_state(t), self.logger.due_image(t)
        label_due = image_due and self.demo_labels
        if state_due or image_due:
            refresh_kinematics(self.model, data)
        if state_due or label_due:  # a label frame's state is logged with it, at any frame rate
            self.log_state()
        if image_due:
            self.logger.log_camera_frame(t, self.camera.name, data, self.renderer)
            if label_due:
                self._log_label(t)

    def _log_label(self, t: float) -> None:
        """Ground truth for a demonstration frame (same timestamp as its image)."""
        kp = keypoints_world(self.model, self.data, self.task)
        uv, z = self.camera.project(kp)
        seg = self.renderer.segmentation_body(self.data)
        windows = np.array([k.visibility_window_px for k in self.task.keypoints])
        visible = keypoint_visibility(uv, z, keypoint_body_ids(self.model, self.task), seg, windows)
        self.logger.log_label(t, LabelMessage(
            camera=self.camera.name, keypoint_names=list(self.task.keypoint_names),
            keypoints_world_m=kp.tolist(), visible=visible.tolist(), gripper_closed=self.gripper_closed))

    # -- what the loop did ---------------------------------------------------------------
    def decision(self, obs: Observation, decision: Decision, targets: Targets3D) -> None:
        """One decision: its frame and depth, the sub-task and pixels chosen, their 3D targets, the overlay."""
        if self.logger is None:
            return
        from hsim.log.images import draw_overlay

        t = obs.time_s
        names = list(self.task.keypoint_names)
        self.logger.log_image(t, self.camera.name, obs.rgb)
        self.logger.log_depth(t, self.camera.name, obs.depth_m)
        chosen = [] if decision.subtask is None else list(self.task.subtasks[decision.subtask].keypoints)
        idx = [names.index(k) for k in chosen]
        self.logger.log_decision(t, DecisionMessage(
            sub_task=decision.subtask_name,
            sub_task_index=decision.subtask,
            camera=self.camera.name,
            labels=chosen,
            pixels_uv=decision.keypoints_uv[idx].tolist() if idx else [],
            all_pixels_uv={n: decision.keypoints_uv[i].tolist() for i, n in enumerate(names)},
            confidence=float(decision.confidence),
            class_probs=None if decision.class_probs is None else decision.class_probs.tolist(),
            target_world_m={n: targets[n].tolist() for n in targets.names},
        ))
        self.logger.log_scene(t, [targets_drawing(targets, decision.subtask_name)])
        overlay = draw_overlay(obs.rgb, decision.keypoints_uv[idx] if idx else np.zeros((0, 2)), chosen,
                               heatmap=decision.heatmap)
        self.logger.log_overlay(t, self.camera.name, overlay)

    def event(self, kind: str | EventKind, t_s: float | None = None, **fields: Any) -> None:
        """Log an ``/hsim/event`` (now, or at ``t_s``)."""
        if self.logger is not None:
            t = float(self.data.time) if t_s is None else t_s
            self.logger.log_event(t, EventMessage(kind=EventKind(kind), **fields))

    def expert_boundary(self) -> None:
        """The expert finished a sub-task at the gripper's last change (a grasp that held, a release)."""
        self._expert_phase += 1
        self.event(EventKind.EXPERT_PHASE, self.last_gripper_change_t, phase=self._expert_phase)

    def primitive_start(self, name: str, target: np.ndarray | None) -> tuple[float, np.ndarray]:
        """A primitive starts toward ``target``: its event; returns (time, the hand's position) for its end."""
        self.target_world = None if target is None else np.asarray(target, dtype=float)
        self.event(EventKind.PRIMITIVE_START, primitive=name,
                   target_world_m=None if target is None else np.asarray(target).tolist())
        return float(self.data.time), self.data.site_xpos[self._grip_site].copy()

    def primitive_end(self, number: int, name: str, start: tuple[float, np.ndarray], res: PrimitiveResult) -> None:
        """The ``number``-th primitive ended: its planned path, drawn from its start, and its event."""
        if self.logger is not None:
            drawn = primitive_drawings(number, name, start[1], res)
            if drawn:
                self.logger.log_scene(start[0], drawn)
        self.event(EventKind.PRIMITIVE_END, primitive=name, success=res.success, reason=res.failure,
                   sim_s=res.sim_s, wall_s=res.wall_s)


__all__ = ["EpisodeRecorder", "refresh_kinematics"]
