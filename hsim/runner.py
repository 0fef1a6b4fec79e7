"""The closed loop: render, decide, back-project, act, repeat; and runs of many episodes.

One episode::

    reset(seed) -> open the gripper at the parking posture
    loop until the policy says done or the time limit:
        render the perception camera (rgb, depth)
        decision = policy.decide(observation)          # sub-task + keypoint pixels
        targets  = back_project(decision, depth)        # calibrated camera
        run the sub-task's primitive (pick / place) with the targets
        park the arm out of the camera's way, look again
    success = the task's rule on the final state        # judges, never steers

Perception never sees simulator state except through pixels (the oracle
reads ground truth but speaks pixels, like SEA Net). The runner reads the
simulator only to log it and to judge the result.
"""

from __future__ import annotations

import json
import math
import multiprocessing as mp
import os
import signal
import time
from contextlib import ExitStack
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import mujoco
import numpy as np

from controllers import RobotConfig, Workspace, bind
from controllers.primitives import MotionPrimitives
from controllers.primitives import GraspRecord, PrimitiveResult  # noqa: E402
from hsim.errors import InvalidConfig
from hsim.keypoints import keypoints_world
from hsim.render import CameraRenderer
from hsim.scene import Scene, load
from hsim.scene_info import perception_camera
from hsim.targets import back_project_keypoints
from hsim.task import Task, objects_on_targets
from perception.camera import CameraModel
from perception.policy import Decision, Observation, PerceptionPolicy

PERCEPTIONS = ("seanet", "oracle", "transporter")


@dataclass(frozen=True)
class RunConfig:
    """A run of episodes.

    Attributes:
        scene: the scene MJCF.
        perception: "seanet", "oracle", or "transporter" (the headless baseline
            of the data-efficiency study; needs ``checkpoint``).
        episodes: how many; episode i uses seed ``seed + i``.
        out_dir: where summary.json and the MCAP files go.
        workers: parallel processes (results identical to a serial run).
        checkpoint: SEA Net or Transporter checkpoint (None: the packaged SEA Net default;
            the Transporter baseline has none).
        calibration: camera calibration file (None: the scene's own camera).
        log: write one MCAP file per episode.
        max_grasp_failures: missed grasps tolerated per episode before giving up.
        max_looks: consecutive low-confidence (or invalid-depth) looks before giving up.
        min_confidence: decisions below this make the runner look again.
        image_rate_hz: rate of the logged camera stream (decision frames are always logged).
        state_rate_hz: rate of /tf and /joint_states in the log.
        demo_frame_rate_hz: when set (``hsim collect``), the camera stream runs at this
            rate through the whole episode and every streamed frame also gets a
            ``/hsim/label`` message: keypoint world poses, their visibility in the
            rendered segmentation and the gripper command, from which training
            labels are made.
        log_process: write the MCAP files in a separate writer process
            (:mod:`hsim.log_process`) that also renders the camera stream, so
            logging overlaps the physics. None (default): when ``workers`` is 1
            and the machine has a second core; with more workers every core
            already runs an episode, and the episodes log in-process.
        stream_antialias: render the logged camera stream (the frames between
            decisions) exactly like the perception frames; False (default)
            renders it without multisampling when a writer process renders it,
            about half the cost in software GL. Decision frames are always
            logged as perceived, and demonstrations always use perception quality.
        gate_by_grasp: combine the policy's class probabilities with what the
            robot knows of itself: while it holds an object only that object's
            place sub-task is possible, and while it holds nothing no place
            sub-task is. The most probable possible class is taken (the
            controller's own grasp state, never the simulator's object poses).
        follow_task_order: take the sub-task from the task's fixed order and
            the robot's own record (what it holds, what it placed; see
            :func:`perception.transporter_policy.next_in_task_order`) instead of
            the policy's class. An ablation for SEA Net (its keypoint channels
            without its class head); the Transporter baseline always does this.
    """

    scene: Path
    perception: str = "seanet"
    episodes: int = 10
    seed: int = 10000
    out_dir: Path = Path("runs/latest")
    workers: int = 1
    checkpoint: Path | None = None
    calibration: Path | None = None
    log: bool = True
    max_grasp_failures: int = 3
    max_looks: int = 3
    min_confidence: float = 0.5
    image_rate_hz: float = 2.0
    state_rate_hz: float = 50.0
    demo_frame_rate_hz: float | None = None
    gate_by_grasp: bool = True
    follow_task_order: bool = False
    log_process: bool | None = None
    stream_antialias: bool = False

    def __post_init__(self) -> None:
        object.__setattr__(self, "scene", Path(self.scene))
        object.__setattr__(self, "out_dir", Path(self.out_dir))
        if self.perception not in PERCEPTIONS:
            raise InvalidConfig(f"perception must be one of {PERCEPTIONS}, got {self.perception!r}")
        for name in ("episodes", "workers", "max_looks"):
            if int(getattr(self, name)) < 1:
                raise InvalidConfig(f"{name} must be >= 1, got {getattr(self, name)!r}")
        if self.seed < 0:
            raise InvalidConfig(f"seed must be >= 0, got {self.seed}")
        if not self.image_rate_hz > 0:
            raise InvalidConfig(f"image_rate_hz must be positive, got {self.image_rate_hz}")
        if self.log_process and self.workers > 1:
            raise InvalidConfig("log_process needs workers == 1 (pool workers log in-process)")
        if not 0.0 <= self.min_confidence <= 1.0:
            raise InvalidConfig(f"min_confidence must be in [0, 1], got {self.min_confidence}")
        if self.demo_frame_rate_hz is not None:
            if not self.demo_frame_rate_hz > 0:
                raise InvalidConfig(f"demo_frame_rate_hz must be positive, got {self.demo_frame_rate_hz}")
            object.__setattr__(self, "image_rate_hz", float(self.demo_frame_rate_hz))


@dataclass
class EpisodeStats:
    """Figures gathered over one episode (for summary.json and the bars)."""

    decisions: int = 0
    primitives: list[dict[str, Any]] = field(default_factory=list)
    ik_wall_s: list[float] = field(default_factory=list)
    ruckig_wall_s: list[float] = field(default_factory=list)
    ik_max_pos_err_m: float = 0.0
    ik_max_rot_err_deg: float = 0.0
    max_torque_ratio: float = 0.0
    max_tracking_err_rad: float = 0.0
    clipped_steps: int = 0
    joint_limit_violation_rad: float = 0.0
    nan: bool = False
    decision_latency_s: list[dict[str, float]] = field(default_factory=list)
    decision_checks: list[dict[str, Any]] = field(default_factory=list)

    def add(self, res: PrimitiveResult) -> None:
        self.primitives.append({"name": res.name, "success": res.success, "failure": res.failure,
                                "sim_s": round(res.sim_s, 4), "wall_s": round(res.wall_s, 4)})
        self.ik_wall_s += res.ik_wall_s
        self.ruckig_wall_s += list(res.ruckig_wall_s)
        for r in res.ik:
            if r.converged:
                self.ik_max_pos_err_m = max(self.ik_max_pos_err_m, r.position_error_m)
                self.ik_max_rot_err_deg = max(self.ik_max_rot_err_deg, r.rotation_error_deg)
        t = res.tracking
        self.max_torque_ratio = max(self.max_torque_ratio, float(getattr(t, "max_torque_ratio", 0.0)))
        self.max_tracking_err_rad = max(self.max_tracking_err_rad, float(getattr(t, "max_error_rad", 0.0)))
        self.clipped_steps += int(getattr(t, "clipped_steps", 0))

    def as_dict(self) -> dict[str, Any]:
        def stats(v: list[float]) -> dict[str, float]:
            if not v:
                return {"n": 0}
            a = 1000.0 * np.asarray(v)
            return {"n": len(v), "mean_ms": round(float(a.mean()), 3), "max_ms": round(float(a.max()), 3)}

        lat: dict[str, Any] = {}
        if self.decision_latency_s:
            for key in self.decision_latency_s[0]:
                lat[key] = round(1000.0 * float(np.mean([d[key] for d in self.decision_latency_s])), 2)
        return {
            "decisions": self.decisions,
            "primitives": self.primitives,
            "ik_time": stats(self.ik_wall_s),
            "ruckig_time": stats(self.ruckig_wall_s),
            "ik_max_pos_err_mm": round(1000 * self.ik_max_pos_err_m, 4),
            "ik_max_rot_err_deg": round(self.ik_max_rot_err_deg, 4),
            "max_torque_ratio": round(self.max_torque_ratio, 4),
            "max_tracking_err_rad": round(self.max_tracking_err_rad, 5),
            "clipped_steps": self.clipped_steps,
            "joint_limit_violation_rad": round(self.joint_limit_violation_rad, 6),
            "nan": self.nan,
            "decision_latency_ms": lat,
            "decisions_class_ok": sum(int(c["class_ok"]) for c in self.decision_checks),
            "max_keypoint_px_err": max((c["max_px_err"] for c in self.decision_checks
                                        if np.isfinite(c["max_px_err"])), default=0.0),
        }


class EpisodeTimeout(Exception):
    """The episode's simulated time limit passed (raised from the step hook)."""


def robot_config(task: Task) -> RobotConfig:
    from dataclasses import asdict

    return RobotConfig.from_mapping(asdict(task.robot))


def make_policy(config: RunConfig, scene: Scene, data: mujoco.MjData, camera: CameraModel) -> PerceptionPolicy:
    if config.perception == "oracle":
        from hsim.oracle import OraclePolicy

        return OraclePolicy(scene, data, camera)
    from hsim.seanet_policy import SeaNetPolicy
    from hsim.transporter_policy import TransporterPolicy

    # one torch thread per worker process: several workers must not oversubscribe the cores
    threads = max(1, (os.cpu_count() or 1) // config.workers)
    factory = TransporterPolicy if config.perception == "transporter" else SeaNetPolicy
    return factory.from_checkpoint(config.checkpoint, scene.task, num_threads=threads)


def _mat_to_quat_wxyz(R: np.ndarray) -> np.ndarray:
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.asarray(R, dtype=np.float64).reshape(9))
    return q


class Resources:
    """What episodes of one run share in a process: the compiled scene, the
    renderer (an OpenGL context is slow to create) and the controllers."""

    def __init__(self, config: RunConfig, scene: Scene | None = None) -> None:
        self.scene = scene or load(config.scene)
        t = self.scene.task
        self.renderer = CameraRenderer(self.scene.model, t.camera.name, t.camera.width, t.camera.height)
        data = mujoco.MjData(self.scene.model)
        self.scene.reset(data, 0)
        self.robot = bind(robot_config(t), self.scene.model)
        self.primitives = MotionPrimitives(self.robot, Workspace.for_robot(self.robot, data, t.table_top_z_m))
        self.policy: PerceptionPolicy | None = None  # a learned policy is loaded once per process
        self._config = config
        self._log_writer = None
        if config.log and uses_log_process(config):
            # boot it now (imports, scene, GL context), not inside the first episode's wall time
            self.log_writer().wait_ready()

    def log_writer(self):
        """The run's :class:`hsim.log_process.LogWriterProcess` (started on first use)."""
        if self._log_writer is None:
            from hsim.log_process import LogWriterProcess

            cam = self.scene.task.camera
            # Demonstrations' stream frames are training images: perception quality.
            antialias = self._config.demo_frame_rate_hz is not None or self._config.stream_antialias
            self._log_writer = LogWriterProcess(self._config.scene, cam.name, cam.width, cam.height, antialias)
        return self._log_writer

    def close(self) -> None:
        if self._log_writer is not None:
            self._log_writer.close()
            self._log_writer = None
        self.renderer.close()

    def __enter__(self) -> "Resources":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class Episode:
    """One seeded episode of a scene under a perception policy."""

    def __init__(self, config: RunConfig, resources: Resources, seed: int) -> None:
        self.config = config
        self.resources = resources
        self.scene = scene = resources.scene
        self.task = scene.task
        self.seed = seed
        self.model = scene.model
        self.data = mujoco.MjData(scene.model)
        scene.reset(self.data, seed)
        self.camera = perception_camera(scene, self.data, config.calibration)
        self.robot = resources.robot
        self.primitives = resources.primitives
        self.renderer = resources.renderer
        self.stats = EpisodeStats()
        self.logger = None
        self._gripper_closed = False
        self._last_close_t = 0.0
        self._last_open_t = 0.0
        self._expert_phase = 0
        self.target_world: np.ndarray | None = None
        self._free_bodies = [o.body for o in self.task.objects]
        self._static_bodies = [t for _o, t in self.task.success.pairs]
        self._pose_bodies = [(b, scene.body_id(b)) for b in self._free_bodies + self._static_bodies]
        self._grip_site = scene.site_id(self.task.robot.grip_site)
        self._joint_names = [*self.task.robot.arm_joints, *self.task.robot.gripper_joints]
        self._joint_qadr = np.array([scene.joint_qpos_adr(j) for j in self._joint_names])
        self._joint_vadr = np.array([scene.joint_dof_adr(j) for j in self._joint_names])

    # -- logging -----------------------------------------------------------------
    def _poses(self) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        d = self.data
        poses = {"ee": (d.site_xpos[self._grip_site].copy(), _mat_to_quat_wxyz(d.site_xmat[self._grip_site]))}
        for b, bid in self._pose_bodies:
            poses[b] = (d.xpos[bid].copy(), d.xquat[bid].copy())
        if self.target_world is not None:
            poses["target"] = (self.target_world.copy(), np.array([1.0, 0.0, 0.0, 0.0]))
        return poses

    def _log_state(self) -> None:
        d, t = self.data, float(self.data.time)
        self.logger.log_transforms(t, self._poses())
        efforts = np.concatenate([d.actuator_force[self.robot.arm_actuator_ids], np.zeros(len(self.task.robot.gripper_joints))])
        self.logger.log_joint_states(t, self._joint_names, d.qpos[self._joint_qadr], d.qvel[self._joint_vadr], efforts)

    def _hook(self, data: mujoco.MjData) -> bool:
        """Called after every control step: checks, logging, time limit."""
        q = data.qpos[self.robot.arm_qpos_adr]
        if not np.all(np.isfinite(data.qpos)):
            self.stats.nan = True
        over = float(np.max(np.maximum(self.robot.arm_q_min_rad - q, q - self.robot.arm_q_max_rad)))
        self.stats.joint_limit_violation_rad = max(self.stats.joint_limit_violation_rad, over)
        t = float(data.time)
        closed = bool(data.ctrl[self.robot.gripper_actuator_ids[0]] < 0.5 * self.robot.open_ctrl[0])
        if closed != self._gripper_closed:
            self._gripper_closed = closed
            if closed:
                self._last_close_t = t
            else:
                self._last_open_t = t
        if self.logger is not None:
            if self.logger.due_state(t):
                self._log_state()
            if self.logger.due_image(t):
                self.logger.log_camera_frame(t, self.camera.name, data, self.renderer)
                if self.config.demo_frame_rate_hz is not None:
                    self._log_label(t)
        if t > self.task.time_limit_s:
            raise EpisodeTimeout(f"timeout: time limit {self.task.time_limit_s:.0f} s of simulated time reached")
        return True

    # -- the loop ------------------------------------------------------------------
    def observe(self, need_segmentation: bool, held_object: str | None = None,
                placed_objects: tuple[str, ...] = ()) -> tuple[Observation, dict[str, float]]:
        """Render the perception frame; the robot's own grasp record rides along (see Observation)."""
        t0 = time.perf_counter()
        rgb = self.renderer.rgb(self.data)
        depth = self.renderer.depth_m(self.data)
        t1 = time.perf_counter()
        seg = self.renderer.segmentation_body(self.data) if need_segmentation else None
        obs = Observation(rgb=rgb, depth_m=depth, time_s=float(self.data.time), segmentation_body=seg,
                          held_object=held_object, placed_objects=placed_objects)
        return obs, {"render": t1 - t0}

    def _log_decision(self, obs: Observation, decision: Decision, targets_world: dict[str, list[float]]) -> None:
        if self.logger is None:
            return
        from hsim.mcap_log import draw_overlay

        t = obs.time_s
        names = list(self.task.keypoint_names)
        self.logger.log_image(t, self.camera.name, obs.rgb)
        self.logger.log_depth(t, self.camera.name, obs.depth_m)
        chosen = [] if decision.subtask is None else list(self.task.subtasks[decision.subtask].keypoints)
        idx = [names.index(k) for k in chosen]
        self.logger.log_decision(t, {
            "sub_task": decision.subtask_name,
            "sub_task_index": decision.subtask,
            "camera": self.camera.name,
            "labels": chosen,
            "pixels_uv": decision.keypoints_uv[idx].tolist() if idx else [],
            "all_pixels_uv": {n: decision.keypoints_uv[i].tolist() for i, n in enumerate(names)},
            "confidence": float(decision.confidence),
            "class_probs": None if decision.class_probs is None else decision.class_probs.tolist(),
            "target_world_m": targets_world,
        })
        overlay = draw_overlay(obs.rgb, decision.keypoints_uv[idx] if idx else np.zeros((0, 2)), chosen,
                               heatmap=decision.heatmap)
        self.logger.log_overlay(t, self.camera.name, overlay)

    def _log_label(self, t: float) -> None:
        """Ground truth for a demonstration frame (same timestamp as its image)."""
        from hsim.keypoints import keypoint_body_ids, keypoint_visibility

        kp = keypoints_world(self.model, self.data, self.task)
        uv, z = self.camera.project(kp)
        seg = self.renderer.segmentation_body(self.data)
        windows = np.array([k.visibility_window_px for k in self.task.keypoints])
        visible = keypoint_visibility(uv, z, keypoint_body_ids(self.model, self.task), seg, windows)
        self.logger.log_label(t, {"camera": self.camera.name, "keypoint_names": list(self.task.keypoint_names),
                                  "keypoints_world_m": kp.tolist(), "visible": visible.tolist(),
                                  "gripper_closed": self._gripper_closed})

    def _expert_boundary(self, t: float) -> None:
        """The expert finished a sub-task at ``t`` (a grasp that held, a release on the peg)."""
        self._expert_phase += 1
        self._event_at(t, "expert_phase", phase=self._expert_phase)

    def _event_at(self, t: float, kind: str, **fields: Any) -> None:
        if self.logger is not None:
            self.logger.log_event(t, {"kind": kind, **fields})

    def _event(self, kind: str, **fields: Any) -> None:
        if self.logger is not None:
            self.logger.log_event(float(self.data.time), {"kind": kind, **fields})

    def _run_primitive(self, name: str, call: Callable[[], PrimitiveResult], target: np.ndarray | None) -> PrimitiveResult:
        self.target_world = None if target is None else np.asarray(target, dtype=float)
        self._event("primitive_start", primitive=name,
                    target_world_m=None if target is None else np.asarray(target).tolist())
        res = call()
        self.stats.add(res)
        self._event("primitive_end", primitive=name, success=res.success, reason=res.failure,
                    sim_s=res.sim_s, wall_s=res.wall_s)
        return res

    def park(self) -> PrimitiveResult:
        """Back to the initial posture (the camera's view is clear of the arm there)."""
        q = np.array(self.task.robot.init_qpos)
        return self._run_primitive("park", lambda: self.primitives.move_to_joints(self.data, q, hook=self._hook), None)

    def run(self, policy: PerceptionPolicy) -> tuple[bool, str | None]:
        """Run the loop to the end; returns (success, failure reason or None)."""
        task = self.task
        grasps: dict[str, GraspRecord] = {}
        placed: list[str] = []  # objects whose place primitive ended well (the robot's own record)
        grasp_failures = 0
        looks = 0
        failure: str | None = None
        open_res = self._run_primitive(
            "open_gripper",
            lambda: self.primitives.move_to_joints(self.data, np.array(task.robot.init_qpos), self.robot.open_ctrl,
                                                   hook=self._hook), None)
        if not open_res.success:
            return False, open_res.failure
        need_seg = getattr(policy, "name", "") == "oracle"
        while True:
            obs, latency = self.observe(need_seg, next(iter(grasps), None), tuple(placed))
            t0 = time.perf_counter()
            decision = policy.decide(obs)
            if self.config.gate_by_grasp:
                decision = gate_decision(decision, task, obs.held_object)
            if self.config.follow_task_order:
                decision = order_decision(decision, task, obs.held_object, obs.placed_objects)
            latency["infer"] = time.perf_counter() - t0
            t0 = time.perf_counter()
            targets = back_project_keypoints(decision, task, self.camera, obs.depth_m)
            latency["back_project"] = time.perf_counter() - t0
            self.stats.decisions += 1
            self._log_decision(obs, decision, {n: targets[n].tolist() for n in targets.names})
            self._last_check = self.check_decision(decision)
            if decision.done:
                break
            if decision.confidence < self.config.min_confidence or not targets.all_valid:
                looks += 1
                why = ("low confidence" if decision.confidence < self.config.min_confidence
                       else "no valid depth at " + ", ".join(n for n, v in zip(targets.names, targets.valid) if not v))
                self._event("look_again", reason=why, confidence=float(decision.confidence))
                if looks >= self.config.max_looks:
                    failure = f"perception: {why} for {looks} looks in a row ({decision.subtask_name})"
                    break
                self.park()
                continue
            looks = 0
            st = task.subtasks[decision.subtask]
            obj = task.object(st.object)
            body_id = self.scene.body_id(obj.body)
            t_ik = time.perf_counter()
            if st.primitive == "pick":
                handle, center = targets[st.keypoints[0]], targets[st.keypoints[1]]
                place_hint = self._place_hint(st.object, decision, obs)
                res = self._run_primitive("pick", lambda: self.primitives.pick(
                    self.data, handle, center, obj.grasp_offset_m, object_body_id=body_id, hook=self._hook,
                    place_hint_world_m=place_hint), handle)
                latency["ik"] = res.ik[0].wall_s if res.ik else time.perf_counter() - t_ik
                self.stats.decision_latency_s.append(latency)
                self._event("grasp", object=st.object, success=res.success, reason=res.failure)
                if res.success and res.grasp is not None:
                    grasps[st.object] = res.grasp
                    self._expert_boundary(self._last_close_t)
                    continue
                if res.failure_kind == "GraspFailed":
                    grasp_failures += 1
                    if grasp_failures > self.config.max_grasp_failures:
                        failure = f"grasp failed: {res.failure} ({grasp_failures} attempts)"
                        break
                    self.park()
                    continue
                failure = f"pick failed: {res.failure}"
                break
            # place
            grasp = grasps.get(st.object)
            if grasp is None:
                failure = f"perception class wrong: {st.name} chosen while {st.object} is not held"
                break
            peg = targets[st.keypoints[0]]
            res = self._run_primitive("place", lambda: self.primitives.place(
                self.data, peg, grasp, object_body_id=body_id, hook=self._hook), peg)
            latency["ik"] = res.ik[0].wall_s if res.ik else time.perf_counter() - t_ik
            self.stats.decision_latency_s.append(latency)
            grasps.pop(st.object, None)
            if not res.success:
                failure = f"place failed: {res.failure}"
                break
            placed.append(st.object)
            self._expert_boundary(self._last_open_t)
            park = self.park()
            if not park.success:
                failure = f"park failed: {park.failure}"
                break
        success = self.judge()
        if success:
            return True, None
        if failure is None:
            failure = self.diagnose()
        return False, self.classify_failure(failure)

    # -- diagnosis (after the fact; never steers) ------------------------------------
    def check_decision(self, decision: Decision) -> dict[str, Any]:
        """Compare a decision with ground truth: was the sub-task right, how far off were its pixels?"""
        from hsim.oracle import next_subtask, task_progress

        truth = next_subtask(self.scene, task_progress(self.scene, self.data))
        check: dict[str, Any] = {"class_ok": truth == decision.subtask, "true_subtask": truth, "max_px_err": 0.0}
        if decision.subtask is not None:
            uv_true, _ = self.camera.project(keypoints_world(self.model, self.data, self.task))
            idx = [self.task.keypoint_index(k) for k in self.task.subtasks[decision.subtask].keypoints]
            err = np.linalg.norm(decision.keypoints_uv[idx] - uv_true[idx], axis=1)
            check["max_px_err"] = float(np.nanmax(err)) if np.isfinite(err).any() else float("nan")
        self.stats.decision_checks.append(check)
        return check

    KEYPOINT_OFF_PX = 3.0

    def classify_failure(self, failure: str) -> str:
        """Prefix a failure with its kind: perception class wrong / keypoint off / grasp / place / timeout."""
        check = getattr(self, "_last_check", None)
        kinds = ("timeout", "perception", "simulation", "park failed")
        if check is None or failure.startswith(kinds):
            return failure
        if not check["class_ok"] and not failure.startswith("perception class wrong"):
            truth = "done" if check["true_subtask"] is None else self.task.subtasks[check["true_subtask"]].name
            return f"perception class wrong (should be {truth}): {failure}"
        if check["max_px_err"] > self.KEYPOINT_OFF_PX:
            return f"keypoint off by {check['max_px_err']:.1f} px: {failure}"
        return failure

    def _place_hint(self, object_name: str, decision: Decision, obs: Observation) -> np.ndarray | None:
        """Where the object will go (its place sub-task's keypoint, if the policy sees it now)."""
        for st in self.task.subtasks:
            if st.primitive == "place" and st.object == object_name:
                t = back_project_keypoints(decision, self.task, self.camera, obs.depth_m, names=st.keypoints)
                if t.all_valid:
                    return t.pos_world_m[0]
        return None

    # -- judging -------------------------------------------------------------------
    def object_state(self) -> dict[str, bool]:
        d = self.data
        obj = {o.name: d.xpos[self.scene.body_id(o.body)].copy() for o in self.task.objects}
        tgt = {t: d.xpos[self.scene.body_id(t)].copy() for _o, t in self.task.success.pairs}
        return objects_on_targets(self.task, obj, tgt, d.site_xpos[self._grip_site].copy())

    def judge(self) -> bool:
        return all(self.object_state().values())

    def diagnose(self) -> str:
        """Why an episode that ran to its end did not succeed (from the final state)."""
        states = self.object_state()
        missing = [o for o, ok in states.items() if not ok]
        return f"place failed: {', '.join(missing)} not on target at the end"


def gate_decision(decision: Decision, task: Task, held_object: str | None) -> Decision:
    """The most probable sub-task the robot can do given what it holds (see RunConfig.gate_by_grasp).

    Decisions without class probabilities (the oracle's) pass unchanged.
    """
    if decision.class_probs is None:
        return decision
    from dataclasses import replace

    from perception.policy import DONE

    n = len(task.subtasks)
    possible = np.zeros(n + 1, dtype=bool)
    for i, st in enumerate(task.subtasks):
        possible[i] = (st.primitive == "place" and st.object == held_object) or \
                      (st.primitive == "pick" and held_object is None)
    possible[n] = held_object is None
    probs = np.where(possible, decision.class_probs, 0.0)
    c = int(np.argmax(probs))
    if c == (n if decision.subtask is None else decision.subtask):
        return decision
    confidence = float(probs[c] / max(probs.sum(), 1e-12))
    if c == n:
        return replace(decision, subtask=None, subtask_name=DONE, confidence=confidence)
    return replace(decision, subtask=c, subtask_name=task.subtasks[c].name, confidence=confidence)


def order_decision(decision: Decision, task: Task, held_object: str | None,
                   placed_objects: tuple[str, ...]) -> Decision:
    """The decision with its sub-task replaced by the task's order (see RunConfig.follow_task_order).

    The keypoint pixels stay the policy's; the confidence becomes 1 (the
    order is certain) and a heatmap of another channel is dropped.
    """
    from dataclasses import replace

    from perception.policy import DONE
    from perception.transporter_policy import SubtaskStep, next_in_task_order

    steps = [SubtaskStep(st.name, st.primitive, st.object, ()) for st in task.subtasks]
    c = next_in_task_order(steps, held_object, placed_objects)
    if c == decision.subtask:
        return replace(decision, confidence=1.0)
    if c is None:
        return replace(decision, subtask=None, subtask_name=DONE, confidence=1.0, heatmap=None)
    return replace(decision, subtask=c, subtask_name=task.subtasks[c].name, confidence=1.0, heatmap=None)


def _sigterm_to_interrupt(_signum: int, _frame: Any) -> None:
    raise KeyboardInterrupt("SIGTERM")


def _policy_for(config: RunConfig, ep: Episode) -> PerceptionPolicy:
    if config.perception == "oracle":
        return make_policy(config, ep.scene, ep.data, ep.camera)  # reads this episode's state
    if ep.resources.policy is None:
        ep.resources.policy = make_policy(config, ep.scene, ep.data, ep.camera)
    return ep.resources.policy


def uses_log_process(config: RunConfig) -> bool:
    """Whether a run logs through a writer process (see ``RunConfig.log_process``)."""
    if config.log_process is not None:
        return config.log_process
    return config.workers == 1 and (os.cpu_count() or 1) > 1


def run_episode(config: RunConfig, seed: int, resources: Resources | None = None,
                policy_factory: Callable[[Episode], PerceptionPolicy] | None = None) -> dict[str, Any]:
    """Run one episode; returns its summary.json entry."""
    with ExitStack() as stack:
        if resources is None:
            resources = stack.enter_context(Resources(config))
        wall0 = time.perf_counter()
        ep = Episode(config, resources, seed)
        mcap_path = config.out_dir / f"episode_{seed}.mcap"
        policy = policy_factory(ep) if policy_factory else _policy_for(config, ep)
        checkpoint = getattr(policy, "checkpoint_path", None)
        if config.log:
            from hsim.mcap_log import EpisodeLogger, LogRates

            open_logger = resources.log_writer().open if uses_log_process(config) else EpisodeLogger
            ep.logger = stack.enter_context(open_logger(
                config.out_dir, seed, scene=str(config.scene), perception=config.perception,
                checkpoint=None if checkpoint is None else str(checkpoint),
                rates=LogRates(image_rate_hz=config.image_rate_hz, state_rate_hz=config.state_rate_hz)))
            ep.logger.log_calibration(0.0, ep.camera.name, ep.camera.K, ep.camera.width_px, ep.camera.height_px,
                                      ep.camera.T_world_cam)
        try:
            success, failure = ep.run(policy)
        except EpisodeTimeout as exc:
            success, failure = ep.judge(), None if ep.judge() else str(exc)
        if ep.stats.nan:
            success, failure = False, "simulation produced NaN"
        entry = {
            "seed": seed,
            "success": bool(success),
            "wall_s": round(time.perf_counter() - wall0, 3),
            "sim_s": round(float(ep.data.time), 3),
            "mcap": str(mcap_path) if config.log else None,
            "failure": failure,
            "stats": ep.stats.as_dict(),
        }
        if ep.logger is not None:
            ep._log_state()  # the final state, unconditionally
            ep.logger.close({"success": entry["success"], "failure": failure, "interrupted": False,
                             "stats": entry["stats"]})
    return entry


_WORKER_RESOURCES: Resources | None = None


def _worker_init() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent handles Ctrl-C
    os.environ.setdefault("OMP_NUM_THREADS", "1")


def _worker(args: tuple[RunConfig, int]) -> dict[str, Any]:
    global _WORKER_RESOURCES
    config, seed = args
    if _WORKER_RESOURCES is None:
        import atexit

        _WORKER_RESOURCES = Resources(config)
        atexit.register(_WORKER_RESOURCES.close)
    return run_episode(config, seed, _WORKER_RESOURCES)


def format_episode_line(entry: dict[str, Any]) -> str:
    mark = "ok  " if entry["success"] else "FAIL"
    line = f"seed {entry['seed']:>6}  {mark}  sim {entry['sim_s']:6.2f} s  wall {entry['wall_s']:6.2f} s"
    return line + (f"  {entry['failure']}" if entry["failure"] else "")


def summarize(config: RunConfig, entries: list[dict[str, Any]], interrupted: bool = False) -> dict[str, Any]:
    entries = sorted(entries, key=lambda e: e["seed"])
    n = len(entries)
    successes = sum(int(e["success"]) for e in entries)
    ik = [e["stats"]["ik_time"].get("mean_ms") for e in entries if e["stats"]["ik_time"].get("n")]
    rk = [e["stats"]["ruckig_time"].get("mean_ms") for e in entries if e["stats"]["ruckig_time"].get("n")]
    failures: dict[str, int] = {}
    for e in entries:
        if e["failure"]:
            kind = e["failure"].split(":")[0].split(" (")[0].split(" by ")[0]
            failures[kind] = failures.get(kind, 0) + 1
    return {
        "scene": str(config.scene),
        "perception": config.perception,
        "follow_task_order": config.follow_task_order or config.perception == "transporter",
        "checkpoint": None if config.checkpoint is None else str(config.checkpoint),
        "calibration": None if config.calibration is None else str(config.calibration),
        "out_dir": str(config.out_dir),
        "episodes": n,
        "episodes_requested": config.episodes,
        "seeds": [config.seed, config.seed + config.episodes - 1],
        "successes": successes,
        "success_rate": successes / n if n else 0.0,
        "interrupted": interrupted,
        "failures_by_kind": failures,
        "ik_time_mean_ms": round(float(np.mean(ik)), 3) if ik else None,
        "ruckig_time_mean_ms": round(float(np.mean(rk)), 3) if rk else None,
        "max_ik_pos_err_mm": max((e["stats"]["ik_max_pos_err_mm"] for e in entries), default=None),
        "max_ik_rot_err_deg": max((e["stats"]["ik_max_rot_err_deg"] for e in entries), default=None),
        "max_torque_ratio": max((e["stats"]["max_torque_ratio"] for e in entries), default=None),
        "max_joint_limit_violation_rad": max((e["stats"]["joint_limit_violation_rad"] for e in entries), default=None),
        "any_nan": any(e["stats"]["nan"] for e in entries),
        "episodes_list": entries,
    }


def _write_summary(config: RunConfig, entries: list[dict[str, Any]], interrupted: bool) -> dict[str, Any]:
    summary = summarize(config, entries, interrupted)
    path = config.out_dir / "summary.json"
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(summary, indent=2))
    tmp.replace(path)
    return summary


def run_episodes(config: RunConfig, progress: bool = True,
                 on_episode: Callable[[dict[str, Any]], None] | None = None) -> dict[str, Any]:
    """Run ``config.episodes`` episodes; summary.json is rewritten after each one.

    An interrupt (Ctrl-C, SIGTERM) stops the run: finished episodes stay in
    summary.json (marked ``interrupted``) and their MCAP files are complete;
    the episode in progress closes its MCAP file as interrupted.
    """
    from tqdm import tqdm

    config.out_dir.mkdir(parents=True, exist_ok=True)
    scene = load(config.scene)  # fail fast on a bad scene, before any worker starts
    if config.perception != "oracle":
        from hsim.seanet_policy import SeaNetPolicy
        from hsim.transporter_policy import TransporterPolicy

        (TransporterPolicy if config.perception == "transporter" else SeaNetPolicy).check_checkpoint(
            config.checkpoint, scene.task)
    seeds = [config.seed + i for i in range(config.episodes)]
    entries: list[dict[str, Any]] = []
    previous = signal.getsignal(signal.SIGTERM)
    previous_int = signal.getsignal(signal.SIGINT)
    signal.signal(signal.SIGTERM, _sigterm_to_interrupt)
    # Ctrl-C must stop a run even when the parent process left SIGINT ignored
    signal.signal(signal.SIGINT, signal.default_int_handler)
    bar = tqdm(total=len(seeds), desc=f"{config.perception} episodes", unit="ep", disable=not progress, leave=False)
    resources = Resources(config, scene) if config.workers == 1 else None
    try:
        if resources is not None:
            results = (run_episode(config, seed, resources) for seed in seeds)
            pool = None
        else:
            pool = mp.get_context("spawn").Pool(config.workers, initializer=_worker_init)
            results = pool.imap(_worker, [(config, s) for s in seeds])
        try:
            for entry in results:
                entries.append(entry)
                _write_summary(config, entries, interrupted=False)
                bar.update(1)
                if on_episode:
                    bar.clear()
                    on_episode(entry)
        finally:
            if pool is not None:
                pool.terminate()
    except KeyboardInterrupt:
        bar.close()
        summary = _write_summary(config, entries, interrupted=True)
        raise RunInterrupted(summary) from None
    finally:
        bar.close()
        if resources is not None:
            resources.close()
        signal.signal(signal.SIGTERM, previous)
        signal.signal(signal.SIGINT, previous_int)
    return _write_summary(config, entries, interrupted=False)


class RunInterrupted(KeyboardInterrupt):
    """A run stopped by Ctrl-C or SIGTERM; ``summary`` holds the finished episodes."""

    def __init__(self, summary: dict[str, Any]) -> None:
        super().__init__("interrupted")
        self.summary = summary
