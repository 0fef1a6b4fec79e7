"""Re-rendering logged demonstrations: their kinematic state, under other scene appearances.

A demonstration's log holds its whole kinematic state at every camera frame
(``/joint_states``: the arm and finger joints; ``/tf``: the free bodies' world
poses), so each frame can be rendered again under any appearance that
:mod:`hsim.world.randomize` draws (light, surfaces, a moved camera, clutter): variety
that costs no demonstrations. With the scene's own appearance the re-rendered
frame is the logged one (``tests/test_rerender.py`` checks it within 2/255).

:func:`demo_views` turns one labelled demonstration into training samples in a
perception view (:mod:`perception.geometry.views`): for every frame, the original
appearance and ``appearances - 1`` drawn ones, each with its keypoints
projected through the camera it was rendered with and its visibility from the
rendered segmentation. With ``turn_objects`` the drawn samples also turn every
object that rests away from the hand about its own vertical axis (a nut on the
table or on its peg turns freely there), its keypoints turning with it: the nut
yaws a handful of demonstrations never showed, still at no demonstration's cost.
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass

import mujoco
import numpy as np

from controllers.gripper import opening_fraction
from hsim.log.reader import EpisodeLog
from hsim.world.render import CameraRenderer
from hsim.scene import Scene
from hsim.world.task import Task
from hsim.world.truth import keypoint_body_ids, keypoint_visibility, keypoints_world
from perception.geometry.camera import CameraModel
from perception.data.keypoint_data import KeypointDataset
from perception.geometry.views import ViewSpec, in_view, render_view, world_to_view_uv


@dataclass(frozen=True)
class KinematicState:
    """What a frame's rendering depends on, as logged.

    Attributes:
        t_s: simulation time, seconds.
        joint_qpos: joint name -> position (rad or m): the arm and finger joints of ``/joint_states``.
        body_poses: free body (and moved fixture) name -> (pos (3,) world m, quat (4,) wxyz) from ``/tf``.
    """

    t_s: float
    joint_qpos: dict[str, float]
    body_poses: dict[str, tuple[np.ndarray, np.ndarray]]

    def gripper_opening(self, task: Task) -> float:
        """The fingers' opening, a fraction of fully open (what the robot's encoders read)."""
        return opening_fraction(np.array([self.joint_qpos[j] for j in task.robot.gripper_joints]),
                                np.array(task.robot.gripper_open_ctrl))


HAND_CLEARANCE_M = 0.12  # an object whose centre is this far from every finger is turned
UPRIGHT_COS = 0.98  # ... when its own z axis is within ~11 degrees of the vertical


def _quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product of two wxyz quaternions."""
    w1, x1, y1, z1 = a
    w2, x2, y2, z2 = b
    return np.array([w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2, w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                     w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2, w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2])


def turned_state(scene: Scene, data: mujoco.MjData, state: KinematicState, seed: int) -> KinematicState:
    """``state`` with every upright object that rests away from the fingers turned about its own
    vertical axis by a yaw drawn from ``seed`` (``data`` must hold ``state``, forwarded)."""
    rng = np.random.default_rng(seed)
    fingers = np.array([data.xpos[scene.body_id(b)] for b in scene.task.robot.finger_bodies])
    poses = dict(state.body_poses)
    for obj in scene.task.objects:
        pos, quat = poses[obj.body]
        yaw = rng.uniform(0.0, 2.0 * np.pi)
        z_axis = np.asarray(data.xmat[scene.body_id(obj.body)]).reshape(3, 3)[:, 2]
        far = np.min(np.linalg.norm(fingers - np.asarray(pos), axis=1)) > HAND_CLEARANCE_M
        if far and z_axis[2] >= UPRIGHT_COS:
            turn = np.array([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])
            poses[obj.body] = (np.asarray(pos), _quat_mul(turn, np.asarray(quat)))
    return KinematicState(state.t_s, state.joint_qpos, poses)


def _key(t_s: float) -> int:
    return int(round(t_s * 1e6))


def kinematic_states(log: EpisodeLog, task: Task) -> dict[int, KinematicState]:
    """Every logged state with both ``/joint_states`` and the objects' ``/tf``, keyed by time in microseconds."""
    bodies = [o.body for o in task.objects] + [f.body for f in task.fixtures]
    tf = {_key(r.t_s): r.poses for r in log.transforms if all(b in r.poses for b in bodies)}
    out: dict[int, KinematicState] = {}
    for js in log.joint_states:
        k = _key(js.t_s)
        if k in tf:
            out[k] = KinematicState(js.t_s, dict(zip(js.names, js.position.tolist())),
                                    {b: (tf[k][b].pos_m, tf[k][b].quat_wxyz) for b in bodies})
    return out


def state_at(states: dict[int, KinematicState], t_s: float) -> KinematicState | None:
    return states.get(_key(t_s))


def set_state(scene: Scene, data: mujoco.MjData, state: KinematicState) -> None:
    """Write a logged state into ``data`` (joints by name, free bodies through their free joints, the
    fixtures a wide reset moved into the model) and forward."""
    for f in scene.task.fixtures:
        pos, quat = state.body_poses[f.body]
        bid = scene.body_id(f.body)
        scene.model.body_pos[bid] = pos
        scene.model.body_quat[bid] = quat
    for name, q in state.joint_qpos.items():
        data.qpos[scene.joint_qpos_adr(name)] = q
    for obj in scene.task.objects:
        pos, quat = state.body_poses[obj.body]
        adr = scene.joint_qpos_adr(obj.joint)
        data.qpos[adr:adr + 3] = pos
        data.qpos[adr + 3:adr + 7] = quat
    data.qvel[:] = 0.0
    mujoco.mj_forward(scene.model, data)


@dataclass(frozen=True)
class RenderedFrame:
    """One re-rendered frame.

    Attributes:
        rgb: (H, W, 3) uint8, or None when not asked for.
        depth_m: (H, W) float32 camera-frame depth, metres.
        segmentation_body: (H, W) int32 body id per pixel.
        camera: the camera it was rendered with (moved, if the appearance moved it), analytic.
        keypoints_world_m: (K, 3) the task's keypoints in the rendered state, metres.
    """

    rgb: np.ndarray | None
    depth_m: np.ndarray
    segmentation_body: np.ndarray
    camera: CameraModel
    keypoints_world_m: np.ndarray


class FrameRenderer:
    """Renders a scene's perception camera at logged states, under its own or a drawn appearance.

    Args:
        scene: the scene; to draw appearances it must be loaded with a randomisation
            (``hsim.scene.load(path, randomization=...)``).
        rgb: render colour too (a view without an rgb channel does not need it).
    """

    def __init__(self, scene: Scene, rgb: bool = True) -> None:
        self.scene = scene
        cam = scene.task.camera
        self.data = mujoco.MjData(scene.model)
        scene.reset(self.data, 0)
        # Multisampling smooths colour only: without it depth and segmentation are the same to the pixel
        # (0 differing pixels over 80 frames of four scenes; tests/test_rerender.py checks it) and
        # a quarter cheaper in software GL, so a renderer that draws no colour renders one sample per pixel.
        self.renderer = CameraRenderer(scene.model, cam.name, cam.width, cam.height, antialias=rgb)
        self.want_rgb = rgb

    def render(self, state: KinematicState, appearance_seed: int | None = None,
               turn_seed: int | None = None) -> RenderedFrame:
        """The frame of ``state``: the scene's own appearance (None) or the one drawn from ``appearance_seed``;
        with ``turn_seed``, resting objects turned (:func:`turned_state`; the frame's keypoints follow)."""
        self._pose(state, appearance_seed, turn_seed)
        scene, data = self.scene, self.data
        r = self.renderer
        return RenderedFrame(rgb=r.rgb(data) if self.want_rgb else None, depth_m=r.depth_m(data),
                             segmentation_body=r.segmentation_body(data), camera=scene.camera_model(data),
                             keypoints_world_m=keypoints_world(scene.model, data, scene.task))

    def _pose(self, state: KinematicState, appearance_seed: int | None = None, turn_seed: int | None = None) -> None:
        """Put ``state`` (turned by ``turn_seed``) into the renderer's data under the appearance asked for."""
        from hsim.world import randomize

        scene, data = self.scene, self.data
        set_state(scene, data, state)
        if turn_seed is not None:
            set_state(scene, data, turned_state(scene, data, state, turn_seed))
        if scene.handles is not None:
            if appearance_seed is None:
                randomize.restore(scene.model, data, scene.handles)
            else:
                spec = scene.randomization
                xy = None
                if spec.clutter is not None:
                    xy = {n: data.xpos[scene.body_id(n)][:2].copy() for n in spec.clutter.keep_clear_of}
                randomize.apply(scene.model, data, scene.handles, randomize.sample(spec, appearance_seed, xy))
        elif appearance_seed is not None:
            raise ValueError("the scene has no randomisation to draw an appearance from")

    def depth_m(self, state: KinematicState) -> np.ndarray:
        """The depth image alone of ``state`` under the scene's own appearance: (H, W) float32 metres, the
        ``depth_m`` of :meth:`render` (a third of its work: no colour, no segmentation)."""
        self._pose(state)
        return self.renderer.depth_m(self.data)

    def close(self) -> None:
        self.renderer.close()

    def __enter__(self) -> FrameRenderer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def appearance_seed(demo_seed: int, frame: int, draw: int) -> int:
    """A seed of its own for every (demonstration, frame, draw), never an episode's seed stream."""
    return zlib.crc32(f"rerender:{demo_seed}:{frame}:{draw}".encode()) & 0x7FFFFFFF


def turn_seed(appearance_seed: int) -> int:
    """The seed of a drawn sample's object turns (:func:`turned_state`), from its appearance seed."""
    return appearance_seed ^ 0x5A5A5A5A


def demo_views(demo, renderer: FrameRenderer, view: ViewSpec, frames: np.ndarray,  # noqa: ANN001
               appearances: int, original: bool = True, turn_objects: bool = False) -> KeypointDataset:
    """Training samples of one labelled demonstration (:class:`hsim.demos.labelling.LabelledDemo`).

    Args:
        frames: indices of the demonstration's frames to use.
        appearances: samples per frame.
        original: the first sample of each frame has the scene's own appearance; the others
            (all, when False) are drawn (:func:`appearance_seed`).
        turn_objects: the drawn samples also turn the resting objects (:func:`turned_state`).
    """
    task = renderer.scene.task
    body_ids = keypoint_body_ids(renderer.scene.model, task)
    windows = np.array([k.visibility_window_px for k in task.keypoints])
    images, kp_uv, vis, labels, kp_w, Ks, Ts, grip = [], [], [], [], [], [], [], []
    for i in frames:
        state = demo.states[i]
        opening = state.gripper_opening(task)
        for a in range(appearances):
            seed = None if (original and a == 0) else appearance_seed(demo.seed, int(i), a)
            turn = None if (seed is None or not turn_objects) else turn_seed(seed)
            f = renderer.render(state, seed, turn)
            world = demo.keypoints_world_m[i] if turn is None else f.keypoints_world_m
            uv_cam, z = f.camera.project(world)
            visible = keypoint_visibility(uv_cam, z, body_ids, f.segmentation_body, windows)
            visible &= f.camera.in_image(uv_cam) & (z > 0)
            uv = world_to_view_uv(view, world, f.camera)
            visible &= in_view(view, world, uv, (task.camera.height, task.camera.width))
            images.append(render_view(view, f.rgb, f.depth_m, f.camera).image)
            kp_uv.append(np.where(visible[:, None], uv, 0.0).astype(np.float32))
            vis.append(visible)
            labels.append(demo.labels[i])
            kp_w.append(world)
            Ks.append(f.camera.K)
            Ts.append(f.camera.T_world_cam)
            grip.append(opening)
    n = len(images)
    return KeypointDataset(np.stack(images), np.stack(kp_uv), np.asarray(labels, np.int64), np.stack(vis),
                           np.full(n, demo.seed, np.int64), task.keypoint_names, np.stack(kp_w).astype(np.float64),
                           np.stack(Ks), np.stack(Ts), np.asarray(grip, np.float32))
