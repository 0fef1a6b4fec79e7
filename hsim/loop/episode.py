"""One closed-loop episode: render, decide, back-project, act, repeat.

::

    reset(seed) -> open the gripper at the parking posture
    loop until the policy says done or the time limit:
        render the perception camera (rgb, depth)
        decision = policy.decide(observation)          # sub-task + keypoint pixels
        targets  = back_project(decision, depth)        # calibrated camera
        run the sub-task's action (hsim.actions: pick / place) with the targets
        park the arm out of the camera's way where the action asks, look again
    success = the task's rule on the final state        # judges, never steers

Perception never sees simulator state except through pixels (the oracle
reads ground truth but speaks pixels, like SEA Net). The episode reads the
simulator only to log it, to judge the result and to diagnose a failure.

:class:`Resources` are what the episodes of one process share (the compiled
scene, the renderer, the controllers, the loaded policy, the log writer);
:func:`run_episode` runs one seeded episode and returns its summary.json
entry.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from contextlib import ExitStack
from dataclasses import dataclass, field
from typing import Any

import mujoco
import numpy as np

from controllers import RobotIO, Workspace, bind
from controllers.clearance import HandClearance
from controllers.gripper import opening_fraction
from controllers.primitives import GraspRecord, MotionPrimitives, PrimitiveResult
from hsim.actions import ActionContext, action
from hsim.camera import perception_camera
from hsim.faults import CAMERA_PERIOD_S, MAX_DROPPED_IN_A_ROW, EpisodeFaults, finger_geom_ids
from hsim.failures import Failure, FailureKind, Outcome
from hsim.log.messages import DecisionMessage, EventKind, EventMessage, LabelMessage
from hsim.log.writer import quat_wxyz_from_matrix
from hsim.loop.config import RunConfig
from hsim.loop.decisions import gate_decision, order_decision
from hsim.loop.drawings import primitive_drawings, static_drawings, targets_drawing
from hsim.loop.diagnosis import DecisionCheck, check_decision, diagnose, unmet_at_end
from hsim.loop.held import held_verdict, object_keypoint_names
from hsim.reach import unreachable_reason
from hsim.task import Task
from hsim.loop.stats import EpisodeStats
from hsim.targets import Targets3D, back_project_keypoints
from hsim.policies.registry import LoadedPolicy, load_policy
from hsim.render import CameraRenderer
from hsim.actions.base import ObjectState
from hsim.order import record_states
from hsim.scene import Scene
from hsim.truth import keypoint_body_ids, keypoint_visibility, keypoints_world, task_success
from perception.policy import Decision, Observation, PerceptionPolicy


class EpisodeCutShort(Exception):
    """Raised inside the loop when the episode cannot go on; :attr:`kind` is the failure it ends in (unless the
    task's rule holds all the same)."""

    kind: FailureKind = FailureKind.CRASHED


class EpisodeTimeout(EpisodeCutShort):
    """The episode's simulated time limit passed (raised from the step hook)."""

    kind = FailureKind.TIMEOUT


class FramesLost(EpisodeCutShort):
    """The camera delivered no frame for too many tries in a row (the ``camera`` fault)."""

    kind = FailureKind.UNSURE_PERCEPTION


@dataclass
class LoopState:
    """The loop's own record between decisions.

    Attributes:
        grasps: object -> how its last good grasp holds it (the robot's own record, never the simulator's).
        placed: objects whose action left them placed.
        retries: retryable failures (missed grasps) so far.
        looks: consecutive looks without an actionable decision.
        unchecked: the object of the last pick and where the frame it was decided on saw each object, until
            the look after it checked the hand (None: nothing to check).
    """

    grasps: dict[str, GraspRecord] = field(default_factory=dict)
    placed: list[str] = field(default_factory=list)
    retries: int = 0
    looks: int = 0
    unchecked: tuple[str, dict[str, Targets3D]] | None = None

    @property
    def holding(self) -> str | None:
        """The object the robot holds by its own record, or None."""
        return next(iter(self.grasps), None)


@dataclass(frozen=True)
class StepOutcome:
    """What one decision did to the episode: ``ended`` it (with ``failure``, None: the policy said done) or not."""

    ended: bool
    failure: Failure | None = None


def refresh_kinematics(model: mujoco.MjModel, data: mujoco.MjData) -> None:
    """World poses (bodies, geoms, sites, cameras, lights) of the current joint positions.

    After ``mj_step`` they are those of the step's start, one step behind ``qpos``; a frame
    rendered then would not be the frame of the logged joint states. Recomputing them changes
    no physics (the next step recomputes them from ``qpos`` anyway).
    """
    mujoco.mj_kinematics(model, data)
    mujoco.mj_comPos(model, data)
    mujoco.mj_camlight(model, data)


#: How close the hand may come to a peg: in the rejection test (to the true pegs) and in the loop (to the
#: pegs it sees), m.
REACH_CLEARANCE_M = 0.005
LOOP_CLEARANCE_M = 0.002


def uses_log_process(config: RunConfig, task: Task) -> bool:
    """Whether a run logs through a writer process (see ``RunConfig.log_process``).

    Never for a task whose reset moves fixtures: the writer renders the stream from its own copy of the
    scene, which knows only the objects' state (as it knows no randomisation)."""
    if task.fixtures:
        return False
    if config.log_process is not None:
        return config.log_process
    randomized = config.randomize or config.variant is not None
    return config.workers == 1 and (os.cpu_count() or 1) > 1 and not randomized


class Resources:
    """What the episodes of one run share in a process: the compiled scene, the renderer (an OpenGL
    context is slow to create), the controllers, the loaded policy and the log writer.

    Args:
        config: the run.
        scene: the scene, if already loaded.
        policy: the loaded perception, if already loaded (else loaded here, once).
    """

    def __init__(self, config: RunConfig, scene: Scene | None = None, policy: LoadedPolicy | None = None) -> None:
        self.scene = scene or config.load_scene()
        t = self.scene.task
        # the policy pins its own torch thread count (hsim.policies.registry.INFERENCE_THREADS): a decision
        # never depends on how many workers share the cores
        self.policy = policy or load_policy(config.perception, config.checkpoint, t,
                                            rigid_pairs=config.rigid_pairs, device=config.device)
        self.renderer = CameraRenderer(self.scene.model, t.camera.name, t.camera.width, t.camera.height)
        data = mujoco.MjData(self.scene.model)
        self.scene.reset(data, 0)
        self.robot = bind(t.robot, self.scene.model)
        self.primitives = MotionPrimitives(self.robot, Workspace.for_robot(self.robot, data, t.table_top_z_m))
        # The pegs a reset moves: the rejection test's hand keeps 5 mm clear of where they are, the loop's
        # 2 mm of where it sees them, which leaves a sample accepted by a hair some room for perception's error.
        pegs = [f.body for f in t.fixtures]
        self.reach_clearance = HandClearance(self.robot, pegs, REACH_CLEARANCE_M) if pegs else None
        self.clearance = HandClearance(self.robot, pegs, LOOP_CLEARANCE_M) if pegs else None
        self._config = config
        self._log_writer = None
        if config.log and uses_log_process(config, t):
            try:
                # boot it now (imports, scene, GL context), not inside the first episode's wall time
                self.log_writer().wait_ready()
            except BaseException:  # Ctrl-C while it boots: stop it, or the exit would wait for it
                self.close()
                raise

    def log_writer(self):  # noqa: ANN201
        """The run's :class:`hsim.log.process.LogWriterProcess` (started on first use)."""
        if self._log_writer is None:
            from hsim.log.process import LogWriterProcess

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

    def __enter__(self) -> Resources:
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
        self.appearance, self.placement = scene.reset_episode(self.data, seed)
        self.camera = perception_camera(scene, self.data, config.calibration)
        self.robot = resources.robot
        self.io = RobotIO(self.robot, self.data)  # all the actions and controllers get of the world
        self.primitives = resources.primitives
        self.renderer = resources.renderer
        self.stats = EpisodeStats()
        self.logger: Any = None
        self.target_world: np.ndarray | None = None
        self.last_check: DecisionCheck | None = None
        self._gripper_closed = False
        self._last_gripper_change_t = 0.0
        self._expert_phase = 0
        self.loop_state = LoopState()
        task = self.task
        self._pose_bodies = [(b, scene.body_id(b)) for b in dict.fromkeys(
            [o.body for o in task.objects] + list(task.success.target_bodies) + [f.body for f in task.fixtures])]
        self._grip_site = scene.site_id(task.robot.grip_site)
        self._joint_names = [*task.robot.arm_joints, *task.robot.gripper_joints]
        self._joint_qadr = np.array([scene.joint_qpos_adr(j) for j in self._joint_names])
        self._joint_vadr = np.array([scene.joint_dof_adr(j) for j in self._joint_names])
        spec = config.fault_spec
        self.faults = None if not spec.any else EpisodeFaults(
            spec, seed, self.model, finger_geom_ids(self.model, task.robot.finger_bodies),
            [(o.body, scene.body_id(o.body)) for o in task.objects])

    # -- logging -----------------------------------------------------------------
    def _poses(self) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        d = self.data
        poses = {"ee": (d.site_xpos[self._grip_site].copy(), quat_wxyz_from_matrix(d.site_xmat[self._grip_site]))}
        for b, bid in self._pose_bodies:
            poses[b] = (d.xpos[bid].copy(), d.xquat[bid].copy())
        if self.target_world is not None:
            poses["target"] = (self.target_world.copy(), np.array([1.0, 0.0, 0.0, 0.0]))
        return poses

    def log_state(self) -> None:
        """``/tf`` and ``/joint_states`` of the current state."""
        d, t = self.data, float(self.data.time)
        self.logger.log_transforms(t, self._poses())
        efforts = np.concatenate([d.actuator_force[self.robot.arm_actuator_ids],
                                  np.zeros(len(self.task.robot.gripper_joints))])
        self.logger.log_joint_states(t, self._joint_names, d.qpos[self._joint_qadr], d.qvel[self._joint_vadr], efforts)

    def _hook(self, _io: RobotIO) -> bool:
        """Called after every control step: checks, logging, time limit (on the loop's own simulation state)."""
        data = self.data
        if self.faults is not None and self.faults.step(data) == "push":
            push = self.faults.push
            self.event(EventKind.PUSH, object=push.body,
                       reason=f"{self.faults.spec.push_impulse_N_s} N s push over {push.duration_s} s")
        q = data.qpos[self.robot.arm_qpos_adr]
        if not np.all(np.isfinite(data.qpos)):
            self.stats.nan = True
        over = float(np.max(np.maximum(self.robot.arm_q_min_rad - q, q - self.robot.arm_q_max_rad)))
        self.stats.joint_limit_violation_rad = max(self.stats.joint_limit_violation_rad, over)
        t = float(data.time)
        closed = bool(data.ctrl[self.robot.gripper_actuator_ids[0]] < 0.5 * self.robot.open_ctrl[0])
        if closed != self._gripper_closed:
            self._gripper_closed = closed
            self._last_gripper_change_t = t
        if self.logger is not None:
            state_due, image_due = self.logger.due_state(t), self.logger.due_image(t)
            label_due = image_due and self.config.demo_frame_rate_hz is not None
            if state_due or image_due:
                refresh_kinematics(self.model, data)
            if state_due or label_due:  # a label frame's state is logged with it, at any frame rate
                self.log_state()
            if image_due:
                self.logger.log_camera_frame(t, self.camera.name, data, self.renderer)
                if label_due:
                    self._log_label(t)
        if t > self.task.time_limit_s:
            raise EpisodeTimeout(f"timeout: time limit {self.task.time_limit_s:.0f} s of simulated time reached")
        return True

    def observe(self, need_segmentation: bool, held_object: str | None = None,
                placed_objects: tuple[str, ...] = (), need_rgb: bool = True) -> tuple[Observation, dict[str, float]]:
        """Render the perception frame; the robot's own grasp record rides along (see Observation).

        The RGB image is rendered when the policy reads it (``need_rgb``), the log draws the decision on
        it, or a camera fault acts on it; otherwise the observation carries none.
        """
        t0 = time.perf_counter()
        self._wait_for_frame()
        refresh_kinematics(self.model, self.data)
        want_rgb = need_rgb or self.logger is not None or self.faults is not None
        rgb = self.renderer.rgb(self.data) if want_rgb else None
        depth = self.renderer.depth_m(self.data)
        if self.faults is not None:
            rgb, depth = self.faults.rgb(rgb), self.faults.depth_m(depth)
        t1 = time.perf_counter()
        seg = self.renderer.segmentation_body(self.data) if need_segmentation else None
        opening = opening_fraction(self.io.finger_q_m(), self.robot.open_ctrl)
        obs = Observation(rgb=rgb, depth_m=depth, time_s=float(self.data.time), segmentation_body=seg,
                          held_object=held_object, placed_objects=placed_objects, camera=self.camera,
                          gripper_opening=opening)
        return obs, {"render": t1 - t0}

    def _wait_for_frame(self) -> None:
        """Until the camera's frame arrives (always, but under the ``camera`` fault): a frame that does not
        is asked for again one camera period later, the arm holding still meanwhile."""
        if self.faults is None:
            return
        dropped = 0
        while not self.faults.frame_arrives():
            dropped += 1
            self.event(EventKind.FRAME_DROPPED, reason=f"no frame ({dropped} in a row)")
            if dropped >= MAX_DROPPED_IN_A_ROW:
                raise FramesLost(f"perception: the camera delivered no frame {dropped} times in a row")
            g = self.io.gripper_command()
            self.primitives.tracker.hold(self.io, self.io.arm_q_rad(), CAMERA_PERIOD_S, g, self._hook)

    def _log_decision(self, obs: Observation, decision: Decision, targets: Any) -> None:
        if self.logger is None:
            return
        from hsim.log.writer import draw_overlay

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

    def _log_label(self, t: float) -> None:
        """Ground truth for a demonstration frame (same timestamp as its image)."""
        kp = keypoints_world(self.model, self.data, self.task)
        uv, z = self.camera.project(kp)
        seg = self.renderer.segmentation_body(self.data)
        windows = np.array([k.visibility_window_px for k in self.task.keypoints])
        visible = keypoint_visibility(uv, z, keypoint_body_ids(self.model, self.task), seg, windows)
        self.logger.log_label(t, LabelMessage(
            camera=self.camera.name, keypoint_names=list(self.task.keypoint_names),
            keypoints_world_m=kp.tolist(), visible=visible.tolist(), gripper_closed=self._gripper_closed))

    def log_start(self) -> None:
        """The log's first messages: the camera's calibration and the static 3D scene (table, target bodies)."""
        cam = self.camera
        self.logger.log_calibration(0.0, cam.name, cam.K, cam.width_px, cam.height_px, cam.T_world_cam)
        self.logger.log_scene(0.0, static_drawings(self.model, self.data, self.task))

    def event(self, kind: str | EventKind, t_s: float | None = None, **fields: Any) -> None:
        """Log an ``/hsim/event`` (now, or at ``t_s``)."""
        if self.logger is not None:
            t = float(self.data.time) if t_s is None else t_s
            self.logger.log_event(t, EventMessage(kind=EventKind(kind), **fields))

    def _expert_boundary(self, t: float) -> None:
        """The expert finished a sub-task at ``t`` (a grasp that held, a release on the peg)."""
        self._expert_phase += 1
        self.event(EventKind.EXPERT_PHASE, t, phase=self._expert_phase)

    def run_primitive(self, name: str, call: Callable[[], PrimitiveResult], target: np.ndarray | None) -> PrimitiveResult:
        """Run one primitive call, with its events and figures."""
        self.target_world = None if target is None else np.asarray(target, dtype=float)
        self.event(EventKind.PRIMITIVE_START, primitive=name,
                   target_world_m=None if target is None else np.asarray(target).tolist())
        t_start, start_world_m = float(self.data.time), self.data.site_xpos[self._grip_site].copy()
        res = call()
        self.stats.add(res)
        if self.logger is not None:  # its planned path, known now, drawn from its start
            drawn = primitive_drawings(len(self.stats.primitives), name, start_world_m, res)
            if drawn:
                self.logger.log_scene(t_start, drawn)
        self.event(EventKind.PRIMITIVE_END, primitive=name, success=res.success, reason=res.failure,
                   sim_s=res.sim_s, wall_s=res.wall_s)
        return res

    def park(self) -> PrimitiveResult:
        """Back to the initial posture (the camera's view is clear of the arm there)."""
        q = np.array(self.task.robot.init_qpos)
        return self.run_primitive("park", lambda: self.primitives.move_to_joints(self.io, q, hook=self._hook), None)

    # -- the loop ------------------------------------------------------------------
    def run(self, policy: PerceptionPolicy) -> Failure | None:
        """Run the loop to the end; returns why it failed, or None on success.

        The loop is :meth:`begin`, then :meth:`look`, the policy's decision (:meth:`record_gates`)
        and :meth:`act` until one ends the episode, then :meth:`finish`; ``hsim.gym`` runs the same
        steps with a user's decisions.
        """
        failure = self.begin()
        if failure is not None:
            return failure
        need_seg = bool(getattr(policy, "needs_segmentation", False))
        need_rgb = bool(getattr(policy, "needs_rgb", True))
        while True:
            obs, latency = self.look(need_seg, need_rgb)
            t0 = time.perf_counter()
            decision = self.record_gates(policy.decide(obs), obs)
            latency["infer"] = time.perf_counter() - t0
            step = self.act(obs, decision, latency)
            if step.ended:
                failure = step.failure
                break
        return self.finish(failure)

    def begin(self) -> Failure | None:
        """Open the gripper at the parking posture; the failure if that fails (the episode is over)."""
        self.loop_state = LoopState()
        open_res = self.run_primitive(
            "open_gripper",
            lambda: self.primitives.move_to_joints(self.io, np.array(self.task.robot.init_qpos),
                                                   self.robot.open_ctrl, hook=self._hook), None)
        if not open_res.success:
            return Failure(FailureKind.CONTROL_FAILED, str(open_res.failure))
        return None

    def look(self, need_segmentation: bool, need_rgb: bool = True) -> tuple[Observation, dict[str, float]]:
        """The next decision's frame, with the robot's own record (what it holds, what it placed)."""
        st = self.loop_state
        return self.observe(need_segmentation, st.holding, tuple(st.placed), need_rgb)

    def record_gates(self, decision: Decision, obs: Observation) -> Decision:
        """The policy's decision as the robot's own record lets it stand (``gate_by_grasp``, ``follow_task_order``)."""
        if self.config.gate_by_grasp:
            decision = gate_decision(decision, self.task, obs.held_object, obs.placed_objects)
        if self.config.follow_task_order:
            decision = order_decision(decision, self.task, obs.held_object, obs.placed_objects)
        return decision

    def act(self, obs: Observation, decision: Decision, latency: dict[str, float]) -> StepOutcome:
        """Back-project one decision and run its sub-task's action (or look again); whether that ended the episode.

        Raises:
            EpisodeTimeout: the task's time limit passed during the action.
        """
        task, config, st = self.task, self.config, self.loop_state
        grasps, placed = st.grasps, st.placed
        holding = obs.held_object
        t0 = time.perf_counter()
        targets = back_project_keypoints(decision, task, self.camera, obs.depth_m)
        latency["back_project"] = time.perf_counter() - t0
        self.stats.decisions += 1
        self._log_decision(obs, decision, targets)
        self.last_check = check_decision(self.model, self.data, task, self.camera, decision)
        self.stats.decision_checks.append(self.last_check)
        wrong = self.check_hold(obs, decision)
        if wrong is not None:
            return wrong
        if decision.done:
            return StepOutcome(ended=True)
        if decision.confidence < config.min_confidence or not targets.all_valid:
            st.looks += 1
            why = ("low confidence" if decision.confidence < config.min_confidence
                   else "no valid depth at " + ", ".join(n for n, v in zip(targets.names, targets.valid) if not v))
            self.event(EventKind.LOOK_AGAIN, reason=why, confidence=float(decision.confidence))
            if st.looks >= config.max_looks:
                return StepOutcome(True, Failure(FailureKind.UNSURE_PERCEPTION,
                                                 f"perception: {why} for {st.looks} looks in a row "
                                                 f"({decision.subtask_name})"))
            self.park()
            return StepOutcome(ended=False)
        st.looks = 0
        sub = task.subtasks[decision.subtask]
        act = action(sub.primitive)
        state = record_states(task, holding)[sub.object]
        if not act.ready(state, holding):
            return StepOutcome(True, Failure(FailureKind.CLASS_WRONG, f"perception class wrong: {sub.name} chosen "
                                                                     f"while {act.not_ready_reason(sub.object, holding)}"))
        ctx = ActionContext(
            io=self.io, primitives=self.primitives, hook=self._hook, task=task, subtask=sub,
            obj=task.object(sub.object), targets=targets, grasp=grasps.get(sub.object),
            back_project=lambda names: back_project_keypoints(decision, task, self.camera, obs.depth_m, names),
            run_primitive=self.run_primitive, event=self.event, clearance=self.resources.clearance)
        before = self.sightings(decision, obs) if act.leaves is ObjectState.HELD else {}
        t_ik = time.perf_counter()
        out = act.run(ctx)
        res = out.result
        latency["ik"] = res.ik[0].wall_s if res is not None and res.ik else time.perf_counter() - t_ik
        self.stats.decision_latency_s.append(latency)
        if act.requires is ObjectState.HELD:
            grasps.pop(sub.object, None)  # the action used the grasp up, whatever its result
        if out.success:
            if act.leaves is ObjectState.HELD:
                grasps[sub.object] = out.grasp
                st.unchecked = (sub.object, before)
            elif act.leaves is ObjectState.PLACED:
                placed.append(sub.object)
            self._expert_boundary(self._last_gripper_change_t)
            if act.park_after if sub.park_after is None else sub.park_after:
                park = self.park()
                if not park.success:
                    return StepOutcome(True, Failure(FailureKind.PARK_FAILED, f"park failed: {park.failure}"))
            return StepOutcome(ended=False)
        if out.retry:
            st.retries += 1
            if st.retries > config.max_grasp_failures:
                return StepOutcome(True, Failure(out.failure.kind, f"{out.failure.detail} ({st.retries} attempts)"))
            self.park()
            return StepOutcome(ended=False)
        return StepOutcome(True, out.failure)

    def check_hold(self, obs: Observation, decision: Decision) -> StepOutcome | None:
        """The look after a pick (:mod:`hsim.loop.held`): another object gone from where the fingers closed is
        in the hand, so it is put back where it was picked and the loop looks again (a retry). None when the
        frames say nothing against the robot's record."""
        st = self.loop_state
        pending, st.unchecked = st.unchecked, None
        if pending is None or pending[0] not in st.grasps:
            return None
        meant, before = pending
        grasp_world_m = st.grasps[meant].grip_world_m
        if grasp_world_m is None:
            return None
        verdict = held_verdict(meant, before, self.sightings(decision, obs), grasp_world_m, tuple(st.placed))
        self.event(EventKind.HELD_CHECK, object=meant, held=verdict.in_hand, success=not verdict.wrong)
        if not verdict.wrong:
            return None
        self.stats.wrong_object += 1
        grasp = st.grasps.pop(meant)
        res = self.run_primitive("put_back", lambda: self.primitives.put_back(self.io, grasp, hook=self._hook),
                                 grasp.grip_world_m)
        held = f"{meant} picked, {verdict.left_its_place} held"
        if not res.success:
            return StepOutcome(True, Failure(FailureKind.WRONG_OBJECT, f"{held}; the put-back failed: {res.failure}"))
        st.retries += 1
        if st.retries > self.config.max_grasp_failures:
            return StepOutcome(True, Failure(FailureKind.WRONG_OBJECT, f"{held} ({st.retries} attempts)"))
        self.park()
        return StepOutcome(ended=False)

    def sightings(self, decision: Decision, obs: Observation) -> dict[str, Targets3D]:
        """Where this decision sees each object: its surface keypoints back-projected (:mod:`hsim.loop.held`)."""
        task = self.task
        return {o.name: back_project_keypoints(decision, task, self.camera, obs.depth_m,
                                               object_keypoint_names(task, o.name)) for o in task.objects}

    def finish(self, failure: Failure | None) -> Failure | None:
        """The episode's verdict once the loop ended (with ``failure``, or None when the policy said done)."""
        if self.judge():
            return None
        if failure is None:
            failure = unmet_at_end(self.model, self.data, self.task)
        return diagnose(failure, self.last_check, self.task)

    # -- judging -------------------------------------------------------------------
    def judge(self) -> bool:
        """The task's success rule on the current state."""
        return task_success(self.model, self.data, self.task)


def open_episode_log(config: RunConfig, resources: Resources, ep: Episode, checkpoint: Any) -> Any:
    """The episode's MCAP logger (a context manager, not yet entered): in the run's writer process or in-process."""
    from hsim.log.writer import EpisodeLogger, LogRates

    open_logger = resources.log_writer().open if uses_log_process(config, resources.scene.task) else EpisodeLogger
    return open_logger(
        config.out_dir, ep.seed, scene=str(config.scene), perception=config.perception,
        checkpoint=None if checkpoint is None else str(checkpoint),
        appearance=None if ep.appearance is None else ep.appearance.as_dict(),
        rates=LogRates(image_rate_hz=config.image_rate_hz, state_rate_hz=config.state_rate_hz))


def timed_out(ep: Episode, exc: EpisodeCutShort) -> Failure | None:
    """The verdict of an episode cut short (its time limit passed, its camera gone): success if the rule holds
    all the same."""
    return None if ep.judge() else Failure(exc.kind, str(exc))


def apply_faults(stack: ExitStack, ep: Episode, resources: Resources) -> None:
    """The episode's faults' changes to the shared model and controllers (:mod:`hsim.faults`), undone when
    ``stack`` closes; nothing without faults."""
    if ep.faults is None:
        return
    stack.enter_context(ep.faults.applied())
    tracker = resources.primitives.tracker
    tracker.actuation = ep.faults.actuation(ep.data.ctrl[ep.robot.arm_actuator_ids])
    stack.callback(setattr, tracker, "actuation", None)


def settled(ep: Episode, failure: Failure | None) -> Failure | None:
    """The episode's final failure: a non-finite simulation overrides any other verdict."""
    if ep.stats.nan:
        return Failure(FailureKind.SIMULATION_NAN, "simulation produced NaN")
    return failure


def run_episode(config: RunConfig, seed: int, resources: Resources | None = None,
                policy_for: Callable[[Episode], PerceptionPolicy] | None = None) -> dict[str, Any]:
    """Run one episode; returns its summary.json entry.

    Args:
        resources: the process's shared resources (made and closed here if None).
        policy_for: the policy for the episode (default: the resources' loaded policy).
    """
    with ExitStack() as stack:
        if resources is None:
            resources = stack.enter_context(Resources(config))
        wall0 = time.perf_counter()
        ep = Episode(config, resources, seed)
        mcap_path = config.out_dir / f"episode_{seed}.mcap"
        policy = policy_for(ep) if policy_for else resources.policy.for_episode(ep)
        checkpoint = getattr(policy, "checkpoint_path", None)
        if config.log:
            ep.logger = stack.enter_context(open_episode_log(config, resources, ep, checkpoint))
            ep.log_start()
        apply_faults(stack, ep, resources)
        rejected = unreachable_reason(ep.model, ep.data, ep.task, resources.primitives, resources.reach_clearance)
        if rejected is not None:  # a wide reset's sample the arm cannot do: recorded, not run
            failure = Failure(FailureKind.UNREACHABLE_SAMPLE, rejected)
        else:
            try:
                failure = ep.run(policy)
            except EpisodeCutShort as exc:
                failure = timed_out(ep, exc)
            failure = settled(ep, failure)
        stats = ep.stats.as_dict()
        entry = {
            "seed": seed,
            "success": failure is None,
            "wall_s": round(time.perf_counter() - wall0, 3),
            "sim_s": round(float(ep.data.time), 3),
            "mcap": str(mcap_path) if config.log else None,
            "failure": None if failure is None else failure.detail,
            "failure_kind": None if failure is None else failure.kind.value,
            "stats": stats,
        }
        if ep.task.fixtures:  # a wide reset: where the pegs went, the overlap redraws, whether it was run
            entry["accepted"] = rejected is None
            entry["placement"] = ep.placement.as_dict()
        if ep.logger is not None:
            ep.log_state()  # the final state, unconditionally
            ep.logger.close(Outcome(success=failure is None, failure=failure, stats=stats))
    return entry
