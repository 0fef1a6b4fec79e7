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
from hsim.actions import Action, ActionContext, ActionKind, ActionOutcome, action
from hsim.scene.camera import perception_camera
from hsim.world.faults import CAMERA_PERIOD_S, MAX_DROPPED_IN_A_ROW, EpisodeFaults, finger_geom_ids
from hsim.failures import Failure, FailureKind, Outcome
from hsim.log.messages import EventKind
from hsim.loop.config import RunConfig
from hsim.loop.decisions import gate_decision, order_decision
from hsim.loop.diagnosis import DecisionCheck, check_decision, diagnose, unmet_at_end
from hsim.loop.held import held_verdict, object_keypoint_names
from hsim.actions.reach import unreachable_reason
from hsim.world.task import SubtaskSpec, Task
from hsim.loop.recorder import EpisodeRecorder, refresh_kinematics
from hsim.loop.stats import EpisodeStats
from hsim.world.targets import Targets3D, back_project_keypoints
from hsim.policies.registry import LoadedPolicy, load_policy
from hsim.world.render import CameraRenderer
from hsim.world.task import ObjectState
from hsim.actions.order import record_states
from hsim.scene import Scene
from hsim.world.truth import task_success
from perception.policies.policy import Decision, Observation, PerceptionPolicy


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
        self.recorder = EpisodeRecorder(scene, self.data, self.robot, self.camera, self.renderer,
                                        demo_labels=config.demo_frame_rate_hz is not None)
        self.event = self.recorder.event
        self.last_check: DecisionCheck | None = None
        self.loop_state = LoopState()
        task = self.task
        spec = config.fault_spec
        self.faults = None if not spec.any else EpisodeFaults(
            spec, seed, self.model, finger_geom_ids(self.model, task.robot.finger_bodies),
            [(o.body, scene.body_id(o.body)) for o in task.objects])

    # -- what runs between decisions ------------------------------------------------------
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
        self.recorder.step()
        if float(data.time) > self.task.time_limit_s:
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
        want_rgb = need_rgb or self.recorder.active or self.faults is not None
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

    def run_primitive(self, name: str, call: Callable[[], PrimitiveResult], target: np.ndarray | None) -> PrimitiveResult:
        """Run one primitive call, with its events and figures."""
        start = self.recorder.primitive_start(name, target)
        res = call()
        self.stats.add(res)
        self.recorder.primitive_end(len(self.stats.primitives), name, start, res)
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
        targets = self._perceive(obs, decision, latency)
        wrong = self.check_hold(obs, decision)
        if wrong is not None:
            return wrong
        if decision.done:
            return StepOutcome(ended=True)
        unsure = self._unsure(decision, targets)
        if unsure is not None:
            return unsure
        self.loop_state.looks = 0
        sub, holding = self.task.subtasks[decision.subtask], obs.held_object
        act = action(sub.primitive)
        if not act.ready(record_states(self.task, holding)[sub.object], holding):
            return StepOutcome(True, Failure(FailureKind.CLASS_WRONG, f"perception class wrong: {sub.name} chosen "
                                                                     f"while {act.not_ready_reason(sub.object, holding)}"))
        before = self.sightings(decision, obs) if act.leaves is ObjectState.HELD else {}
        if self.faults is not None and act.kind is ActionKind.PLACE:
            targets = self.faults.place_targets(targets)  # the ``offset`` fault: perception a few mm off
        t_ik = time.perf_counter()
        out = act.run(self._context(sub, decision, obs, targets))
        res = out.result
        latency["ik"] = res.ik[0].wall_s if res is not None and res.ik else time.perf_counter() - t_ik
        self.stats.decision_latency_s.append(latency)
        return self._book(sub, act, out, before)

    def _perceive(self, obs: Observation, decision: Decision, latency: dict[str, float]) -> Targets3D:
        """The decision's keypoints back-projected, logged, and checked against ground truth for the diagnosis."""
        t0 = time.perf_counter()
        targets = back_project_keypoints(decision, self.task, self.camera, obs.depth_m)
        latency["back_project"] = time.perf_counter() - t0
        self.stats.decisions += 1
        self.recorder.decision(obs, decision, targets)
        self.last_check = check_decision(self.model, self.data, self.task, self.camera, decision)
        self.stats.decision_checks.append(self.last_check)
        return targets

    def _unsure(self, decision: Decision, targets: Targets3D) -> StepOutcome | None:
        """Look again (parked) when the policy is unsure or a pixel has no depth; the episode ends after
        ``max_looks`` such looks in a row. None: the decision can be acted on."""
        config, st = self.config, self.loop_state
        if decision.confidence >= config.min_confidence and targets.all_valid:
            return None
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

    def _context(self, sub: SubtaskSpec, decision: Decision, obs: Observation, targets: Targets3D) -> ActionContext:
        """What the sub-task's action gets: the robot, the decision's targets, the robot's own grasp record."""
        task = self.task
        return ActionContext(
            io=self.io, primitives=self.primitives, hook=self._hook, task=task, subtask=sub,
            obj=task.object(sub.object), targets=targets, grasp=self.loop_state.grasps.get(sub.object),
            back_project=lambda names: back_project_keypoints(decision, task, self.camera, obs.depth_m, names),
            run_primitive=self.run_primitive, event=self.event, clearance=self.resources.clearance, action_of=action)

    def _book(self, sub: SubtaskSpec, act: Action, out: ActionOutcome, before: dict[str, Targets3D]) -> StepOutcome:
        """The robot's record after an action (what it holds, what it placed, its retries), and the park after
        it where it asks for one."""
        st = self.loop_state
        if act.requires is ObjectState.HELD:
            st.grasps.pop(sub.object, None)  # the action used the grasp up, whatever its result
        if out.success:
            if act.leaves is ObjectState.HELD:
                st.grasps[sub.object] = out.grasp
                st.unchecked = (sub.object, before)
            elif act.leaves is ObjectState.PLACED:
                st.placed.append(sub.object)
            self.recorder.expert_boundary()
            if act.park_after if sub.park_after is None else sub.park_after:
                park = self.park()
                if not park.success:
                    return StepOutcome(True, Failure(FailureKind.PARK_FAILED, f"park failed: {park.failure}"))
            return StepOutcome(ended=False)
        if out.retry:
            st.retries += 1
            if st.retries > self.config.max_grasp_failures:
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
    """The episode's faults' changes to the shared model and controllers (:mod:`hsim.world.faults`), undone when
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
            ep.recorder.start(stack.enter_context(open_episode_log(config, resources, ep, checkpoint)))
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
        if ep.recorder.active:
            ep.recorder.log_state()  # the final state, unconditionally
            ep.recorder.logger.close(Outcome(success=failure is None, failure=failure, stats=stats))
    return entry
