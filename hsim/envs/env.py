"""A task as a Gymnasium environment whose action is the high-level decision.

One ``step`` is one decision of the closed loop, run by the same code as ``hsim run``
(:class:`hsim.loop.episode.Episode`: :meth:`~hsim.loop.episode.Episode.look`,
:meth:`~hsim.loop.episode.Episode.record_gates`, :meth:`~hsim.loop.episode.Episode.act`,
:meth:`~hsim.loop.episode.Episode.finish`); only the decision comes from the user instead of a
perception policy.

Action (``Dict``):
    ``subtask``: ``Discrete(n_subtasks + 1)``, an index into the task's sub-tasks; ``n_subtasks`` is "done".
    ``pixels``: ``Box((n_keypoints, 2), float64)``, (u, v) of every task keypoint in the perception camera's
    pixels (OpenCV: u right, v down, pixel centres at integers). A pixel outside the image (e.g. -1, -1)
    means "not seen": a chosen sub-task with a keypoint not seen makes the loop look again, as a perception
    policy's unsure decision does.

Observation (``Dict``): ``rgb`` (H, W, 3) uint8 and ``depth_m`` (H, W) float32 frames of the perception
camera; its calibration ``K`` (3, 3) pixels and ``T_world_cam`` (4, 4) metres (OpenCV camera frame);
the robot's own state: ``joint_pos`` (arm then finger joints, rad / m), ``gripper_opening`` (fraction of
fully open), ``held`` (0: nothing, i + 1: the task's object i, by the robot's own grasp record),
``placed`` (per object, placed by the robot's own record); ``time_s`` simulated time.

Reward 1 when the episode ends in success, else 0. ``terminated``: success or a failure the loop does
not recover from (a wrong sub-task, too many missed grasps or unsure looks, an unreachable target...);
``truncated``: the task's simulated time limit passed. ``info``: ``seed``, ``sim_s``, ``decisions``,
``success``, ``failure`` and ``failure_kind`` (the :class:`hsim.failures.FailureKind` identifier; None
until the episode ends or on success).

``reset(seed=S)`` is ``hsim run``'s episode of seed S (the same scene draw; with the oracle's
decisions, :meth:`HsimEnv.oracle_action`, the same outcome and simulated time). Every seed is allowed;
the project trains on seeds below 10000 (``hsim collect`` defaults to 0...) and evaluates from 10000 on
(``hsim run``'s default). ``reset()`` without a seed draws one from the environment's generator.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from hsim.errors import HsimError, InvalidConfig
from hsim.failures import Failure, FailureKind, Outcome
from hsim.loop.config import RunConfig
from hsim.loop.episode import Episode, EpisodeCutShort, Resources, open_episode_log, settled, timed_out
from perception.policies.policy import DONE, Decision, Observation

#: the largest magnitude a calibration entry may take in the observation space (pixels, metres)
_CALIBRATION_BOUND = 1e6
_EPISODE_SEED_MAX = 2**31 - 1


class EnvNotReset(HsimError):
    """``step`` was called before ``reset``, or after the episode ended."""


@dataclass(frozen=True)
class EnvConfig:
    """An environment of one task.

    Attributes:
        scene: scene MJCF file (its task file beside it), e.g. scenes/nut_assembly.xml.
        log_dir: write each episode to ``log_dir/episode_<seed>.mcap`` as ``hsim run`` does (None: no log).
        calibration: camera calibration file from hsim calibrate (default: the scene's own camera).
        randomize: draw the task's scene randomisation from each episode's seed at reset.
        variant: apply this named scene change at every reset instead.
        variants: file of named scene changes (default: scenes/<task>.variants.json beside the scene).
        max_grasp_failures: missed grasps tolerated per episode before the episode fails.
        max_looks: consecutive decisions with a keypoint not seen before the episode fails.
    """

    scene: Path
    log_dir: Path | None = None
    calibration: Path | None = None
    randomize: bool = False
    variant: str | None = None
    variants: Path | None = None
    max_grasp_failures: int = 3
    max_looks: int = 3

    def __post_init__(self) -> None:
        object.__setattr__(self, "scene", Path(self.scene))
        if self.log_dir is not None:
            object.__setattr__(self, "log_dir", Path(self.log_dir))
        self.run_config()  # validates the loop's settings, naming the bad value

    def run_config(self) -> RunConfig:
        """The loop's settings: ``hsim run``'s defaults with this environment's scene, camera and log."""
        return RunConfig(scene=self.scene, perception="oracle", episodes=1, out_dir=self.log_dir,
                         log=self.log_dir is not None, log_process=False, calibration=self.calibration,
                         randomize=self.randomize, variant=self.variant, variants=self.variants,
                         max_grasp_failures=self.max_grasp_failures, max_looks=self.max_looks)


class HsimEnv(gym.Env):
    """One task of hsim as a Gymnasium environment (see the module's docstring for the spaces).

    Args:
        scene: the scene file (``gymnasium.make("hsim/NutAssembly-v0")`` passes it).
        render_mode: None or ``"rgb_array"`` (``render()`` returns the latest perception frame).
        **settings: the other fields of :class:`EnvConfig` (``log_dir``, ``calibration``, ...).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 2}

    def __init__(self, scene: str | Path, render_mode: str | None = None, **settings: Any) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise InvalidConfig(f"render_mode must be None or one of {self.metadata['render_modes']}, got {render_mode!r}")
        self.config = EnvConfig(scene=Path(scene), **settings)
        self.render_mode = render_mode
        self._run_config = self.config.run_config()
        self.scene = self._run_config.load_scene()  # compiled here; the GL context waits for the first reset
        task = self.scene.task
        self.task = task
        self._resources: Resources | None = None
        self._episode: Episode | None = None
        self._stack: Any = None  # the open episode log, if any
        self._obs: Observation | None = None
        self._latency: dict[str, float] = {}
        self._t_observed = 0.0
        self._oracle: Any = None
        self._ended = True
        self._end_failure: Failure | None = None
        self._joint_names = [*task.robot.arm_joints, *task.robot.gripper_joints]
        self._joint_qadr = np.array([self.scene.joint_qpos_adr(j) for j in self._joint_names])
        self._objects = [o.name for o in task.objects]
        w, h = task.camera.width, task.camera.height
        n_kp, n_obj = len(task.keypoint_names), len(self._objects)
        far_m = float(self.scene.model.vis.map.zfar * self.scene.model.stat.extent)
        self.n_subtasks = len(task.subtasks)
        self.action_space = spaces.Dict({
            "subtask": spaces.Discrete(self.n_subtasks + 1),
            "pixels": spaces.Box(low=np.tile([-1.0, -1.0], (n_kp, 1)), high=np.tile([float(w), float(h)], (n_kp, 1)),
                                 shape=(n_kp, 2), dtype=np.float64),
        })
        self.observation_space = spaces.Dict({
            "rgb": spaces.Box(0, 255, (h, w, 3), np.uint8),
            "depth_m": spaces.Box(0.0, far_m, (h, w), np.float32),
            "K": spaces.Box(-_CALIBRATION_BOUND, _CALIBRATION_BOUND, (3, 3), np.float64),
            "T_world_cam": spaces.Box(-_CALIBRATION_BOUND, _CALIBRATION_BOUND, (4, 4), np.float64),
            "joint_pos": spaces.Box(-2 * math.pi, 2 * math.pi, (len(self._joint_names),), np.float64),
            "gripper_opening": spaces.Box(-1.0, 2.0, (1,), np.float32),
            "held": spaces.Discrete(n_obj + 1),
            "placed": spaces.MultiBinary(n_obj),
            "time_s": spaces.Box(0.0, float(task.time_limit_s) + 60.0, (1,), np.float64),
        })

    # -- gymnasium's API ------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[dict, dict]:
        super().reset(seed=seed)
        episode_seed = seed if seed is not None else int(self.np_random.integers(0, _EPISODE_SEED_MAX))
        self._close_episode(None)
        if self._resources is None:
            self._resources = Resources(self._run_config, self.scene)
        ep = self._episode = Episode(self._run_config, self._resources, int(episode_seed))
        self._oracle = None
        self._ended, self._end_failure = False, None
        if self.config.log_dir is not None:
            logger = open_episode_log(self._run_config, self._resources, ep, None)
            entered = logger.__enter__()
            self._stack = logger
            ep.recorder.start(entered)
        try:
            failure = ep.begin()
        except EpisodeCutShort as exc:
            failure = timed_out(ep, exc) or Failure(FailureKind.TIMEOUT, str(exc))
        if failure is not None:  # the start failed: the first step reports it
            self._end_failure = failure
        return self._observe(), self._info(None)

    def step(self, action: dict[str, Any]) -> tuple[dict, float, bool, bool, dict]:
        ep, obs = self._episode, self._obs
        if ep is None or obs is None or self._ended:
            raise EnvNotReset("call reset() before step(), and again once an episode has ended")
        latency = dict(self._latency, infer=time.perf_counter() - self._t_observed)
        timed = False
        if self._end_failure is not None:
            failure, ended = self._end_failure, True
        else:
            decision = ep.record_gates(self.decision(action), obs)
            try:
                out = ep.act(obs, decision, latency)
                ended = out.ended
                failure = ep.finish(out.failure) if ended else None
            except EpisodeCutShort as exc:
                failure, ended = timed_out(ep, exc), True
                timed = failure is not None
        if not ended:
            return self._observe(), 0.0, False, False, self._info(None)
        failure = settled(ep, failure)
        self._ended = True
        self._close_episode(Outcome(success=failure is None, failure=failure, stats=ep.stats.as_dict()))
        obs_out = self._observe()
        truncated = timed and failure is not None and failure.kind is FailureKind.TIMEOUT
        return obs_out, float(failure is None), not truncated, truncated, self._info(failure, ended=True)

    def render(self) -> np.ndarray | None:
        """The latest perception frame, (H, W, 3) uint8 (``render_mode="rgb_array"``), else None."""
        if self.render_mode != "rgb_array":
            return None
        if self._obs is None:
            t = self.task.camera
            return np.zeros((t.height, t.width, 3), np.uint8)
        return self._obs.rgb.copy()

    def close(self) -> None:
        self._close_episode(None)
        if self._resources is not None:
            self._resources.close()
            self._resources = None
        super().close()

    # -- decisions ------------------------------------------------------------------------
    def decision(self, action: dict[str, Any]) -> Decision:
        """The loop's :class:`~perception.policies.policy.Decision` of an action (see the module's docstring).

        Raises:
            InvalidConfig: the action is not of the action space's shape (a wrong index or array shape).
        """
        try:
            c = int(action["subtask"])
            uv = np.array(action["pixels"], dtype=np.float64).reshape(len(self.task.keypoint_names), 2)
        except (KeyError, TypeError, ValueError) as exc:
            raise InvalidConfig(f"an action is {{'subtask': int, 'pixels': ({len(self.task.keypoint_names)}, 2)}}, "
                                f"got {action!r:.200} ({exc})") from None
        if not 0 <= c <= self.n_subtasks:
            raise InvalidConfig(f"action subtask must be in [0, {self.n_subtasks}], got {c}")
        w, h = self.task.camera.width, self.task.camera.height
        with np.errstate(invalid="ignore"):
            seen = np.isfinite(uv).all(axis=1) & (uv[:, 0] > -0.5) & (uv[:, 0] < w - 0.5) \
                & (uv[:, 1] > -0.5) & (uv[:, 1] < h - 0.5)
        uv = np.where(seen[:, None], uv, np.nan)
        if c == self.n_subtasks:
            return Decision(subtask=None, subtask_name=DONE, keypoints_uv=uv, keypoint_confidence=seen.astype(float),
                            confidence=1.0)
        needed = [self.task.keypoint_index(k) for k in self.task.subtasks[c].keypoints]
        return Decision(subtask=c, subtask_name=self.task.subtasks[c].name, keypoints_uv=uv,
                        keypoint_confidence=seen.astype(float), confidence=float(bool(seen[needed].all())))

    def action_of(self, decision: Decision) -> dict[str, Any]:
        """The action of a decision (pixels without an estimate become (-1, -1))."""
        uv = np.where(np.isfinite(decision.keypoints_uv), decision.keypoints_uv, -1.0)
        if decision.confidence < self._run_config.min_confidence and decision.subtask is not None:  # unsure: one unseen pixel says so
            kp = [self.task.keypoint_index(k) for k in self.task.subtasks[decision.subtask].keypoints]
            uv[kp[0]] = -1.0
        return {"subtask": self.n_subtasks if decision.subtask is None else int(decision.subtask),
                "pixels": np.asarray(uv, dtype=np.float64)}

    def oracle_action(self) -> dict[str, Any]:
        """The oracle's action for the current observation (ground truth through the same camera: an expert for
        imitation, and the reference ``hsim run --perception oracle`` takes)."""
        ep, obs = self._episode, self._obs
        if ep is None or obs is None or self._ended:
            raise EnvNotReset("call reset() before oracle_action()")
        if self._oracle is None:
            from hsim.policies.oracle import OraclePolicy

            self._oracle = OraclePolicy(ep.scene, ep.data, ep.camera)
        seg = ep.renderer.segmentation_body(ep.data)
        return self.action_of(self._oracle.decide(replace(obs, segmentation_body=seg)))

    @property
    def episode(self) -> Episode | None:
        """The episode in progress (its ``data`` is the simulation state), or None before the first reset."""
        return self._episode

    # -- helpers --------------------------------------------------------------------------
    def _observe(self) -> dict[str, Any]:
        ep = self._episode
        assert ep is not None
        obs, latency = ep.look(need_segmentation=False)
        self._obs, self._latency, self._t_observed = obs, latency, time.perf_counter()
        st = ep.loop_state
        held = 0 if st.holding is None else 1 + self._objects.index(st.holding)
        cam = ep.camera
        return {
            "rgb": obs.rgb.copy(),
            "depth_m": np.asarray(obs.depth_m, dtype=np.float32).copy(),
            "K": np.array(cam.K, dtype=np.float64),
            "T_world_cam": np.array(cam.T_world_cam, dtype=np.float64),
            "joint_pos": ep.data.qpos[self._joint_qadr].astype(np.float64),
            "gripper_opening": np.array([obs.gripper_opening], dtype=np.float32),
            "held": held,
            "placed": np.array([o in st.placed for o in self._objects], dtype=np.int8),
            "time_s": np.array([float(ep.data.time)], dtype=np.float64),
        }

    def _info(self, failure: Failure | None, ended: bool = False) -> dict[str, Any]:
        ep = self._episode
        assert ep is not None
        return {"seed": ep.seed, "sim_s": round(float(ep.data.time), 3), "decisions": ep.stats.decisions,
                "success": ended and failure is None,
                "failure": None if failure is None else failure.detail,
                "failure_kind": None if failure is None else failure.kind.value}

    def _close_episode(self, outcome: Outcome | None) -> None:
        """Close the episode's log: with its outcome, or as interrupted (a reset or close mid-episode)."""
        ep, logger = self._episode, self._stack
        self._stack = None
        if logger is None or ep is None:
            return
        if outcome is None:
            outcome = Outcome(False, Failure(FailureKind.INTERRUPTED, "interrupted (the environment was reset or "
                                                                      "closed before the episode's end)"),
                              interrupted=True)
        ep.recorder.log_state()
        logger.close(outcome)
        ep.recorder.logger = None
