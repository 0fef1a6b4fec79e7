"""Off-screen rendering of a scene camera: RGB, depth in metres, segmentation.

One :class:`CameraRenderer` per camera and resolution; it owns a MuJoCo
``Renderer`` (an OpenGL context) and must be closed, which ``with`` does.
Collision geoms (group 0) are hidden, as robosuite hides them, so frames show
the visual meshes only. Sites are hidden too: they are markers, not surfaces.
robosuite's transparent ones (its grip-site cylinder reaches 10 m down from the
hand) left no colour in the RGB but wrote the depth buffer, a phantom line
under the gripper in every depth image.

Geoms whose bounding sphere lies wholly outside the camera's view frustum are
left out of each frame (:func:`geoms_in_view`). The scene casts no shadows and
the reflection pass is off, so such a geom cannot change a pixel: the frames
are identical with and without culling (a test checks RGB, depth and
segmentation), and software GL skips ~40 % of the Panda's ~170k triangles.

A renderer still open when the interpreter exits (one held by an exception's
traceback, say) is closed before EGL's own exit hook terminates the display;
freed after it, its context would print an ignored ``EGLError`` traceback on
stderr, which breaks the one-line error of a run that stops on bad input.
"""

from __future__ import annotations

import atexit
import math
import weakref
from dataclasses import dataclass

import mujoco
import numpy as np

from hsim.signals import stops_held

HIDDEN_GEOM_GROUPS = (0,)
_CULLED_GROUP = 5  # geoms out of view are moved here for one frame; the option hides it
_OPEN: "weakref.WeakSet[CameraRenderer]" = weakref.WeakSet()  # closed at exit (module docstring)
_close_at_exit_registered = False


def _close_open_renderers() -> None:
    for renderer in list(_OPEN):
        renderer.close()


def _close_at_exit() -> None:
    """Register :func:`_close_open_renderers` once, after the first GL context (so after EGL's exit hook,
    which runs after it: atexit runs last registered first)."""
    global _close_at_exit_registered
    if not _close_at_exit_registered:
        atexit.register(_close_open_renderers)
        _close_at_exit_registered = True


def geoms_in_view(cam_pos_world: np.ndarray, cam_R_world: np.ndarray, fovy_deg: float, aspect: float,
                  geom_pos_world: np.ndarray, geom_radius_m: np.ndarray) -> np.ndarray:
    """Which bounding spheres touch a pinhole camera's view frustum (conservative).

    Args:
        cam_pos_world: (3,) camera position.
        cam_R_world: (3, 3) camera-to-world rotation, MuJoCo convention (looks along -z, y up).
        fovy_deg: vertical field of view; aspect: width / height.
        geom_pos_world: (N, 3) sphere centres; geom_radius_m: (N,) radii.
    Returns:
        (N,) bool, False only for spheres wholly outside one of the four side planes or behind the camera.
    """
    rel = (np.asarray(geom_pos_world) - cam_pos_world) @ cam_R_world
    x, y, z = rel[:, 0], rel[:, 1], -rel[:, 2]
    r = np.asarray(geom_radius_m)
    ty = math.tan(math.radians(fovy_deg) / 2.0)
    tx = ty * aspect
    nx, ny = math.hypot(1.0, tx), math.hypot(1.0, ty)
    return ((z > -r) & ((x - tx * z) / nx < r) & ((-x - tx * z) / nx < r)
            & ((y - ty * z) / ny < r) & ((-y - ty * z) / ny < r))


@dataclass(frozen=True)
class Frame:
    """One rendered view.

    Attributes:
        rgb: (H, W, 3) uint8.
        depth_m: (H, W) float32, z in the camera frame, metres.
        segmentation_body: (H, W) int32 MuJoCo body id seen at each pixel, -1 for background;
            ``None`` unless asked for.
        time_s: simulation time of the frame.
    """

    rgb: np.ndarray
    depth_m: np.ndarray
    segmentation_body: np.ndarray | None
    time_s: float


class CameraRenderer:
    """Renders one named camera of a model at a fixed resolution."""

    def __init__(self, model: mujoco.MjModel, camera: str, width_px: int, height_px: int, *,
                 antialias: bool = True, cull: bool = True) -> None:
        """
        Args:
            antialias: multisample as the model asks (``visual/quality/offsamples``);
                False renders one sample per pixel, ~2x faster in software GL, with
                edges that differ from the perception frames (preview quality).
            cull: leave out geoms wholly outside the view (pixel-identical, faster).
        """
        self._cam_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera)
        if self._cam_id < 0:
            raise ValueError(f"model has no camera {camera!r}")
        self.model = model
        self.camera = camera
        self.width_px = width_px
        self.height_px = height_px
        # The offscreen buffer must hold the frame.
        model.vis.global_.offwidth = max(model.vis.global_.offwidth, width_px)
        model.vis.global_.offheight = max(model.vis.global_.offheight, height_px)
        samples = model.vis.quality.offsamples
        if not antialias:
            model.vis.quality.offsamples = 0  # read once, when the GL context is made
        try:
            # A stop (a booting worker's SIGTERM) held until the GL context is whole: cut inside mujoco's
            # GLContext.__init__ it leaves an object whose finaliser prints an AttributeError at exit.
            with stops_held():
                self._renderer = mujoco.Renderer(model, height=height_px, width=width_px)
        except (mujoco.FatalError, RuntimeError, ValueError) as exc:
            from hsim.errors import RenderError

            line = " ".join(str(exc).split()) or type(exc).__name__
            raise RenderError(f"cannot render {width_px}x{height_px} frames of camera {camera!r}: {line}") from None
        finally:
            model.vis.quality.offsamples = samples
        _OPEN.add(self)
        _close_at_exit()
        self.antialias = antialias
        self.cull = cull
        # The table's reflection pass renders the scene twice; without it RGB is ~3x
        # faster in software GL and differs by ~0.2/255 on average.
        self._renderer.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0
        self._option = mujoco.MjvOption()
        for g in HIDDEN_GEOM_GROUPS:
            self._option.geomgroup[g] = 0
        self._option.geomgroup[_CULLED_GROUP] = 0
        self._option.sitegroup[:] = 0  # markers (module docstring)
        self._geom_body = np.asarray(model.geom_bodyid, dtype=np.int32)
        shown = np.ones(model.ngeom, dtype=bool)
        for g in (*HIDDEN_GEOM_GROUPS, _CULLED_GROUP):
            shown &= model.geom_group != g
        shown &= model.geom_rbound > 0  # rbound 0: a plane (unbounded), never culled
        self._cullable = np.nonzero(shown)[0]  # geoms the option would draw

    def _update_scene(self, data: mujoco.MjData) -> None:
        """``update_scene`` with out-of-view geoms left out (see the module docstring)."""
        if not self.cull:
            self._renderer.update_scene(data, self._cam_id, scene_option=self._option)
            return
        m, ids = self.model, self._cullable
        out = ids[~geoms_in_view(data.cam_xpos[self._cam_id], data.cam_xmat[self._cam_id].reshape(3, 3),
                                 float(m.cam_fovy[self._cam_id]), self.width_px / self.height_px,
                                 data.geom_xpos[ids], m.geom_rbound[ids])]
        groups = m.geom_group[out].copy()
        m.geom_group[out] = _CULLED_GROUP  # visual grouping only; physics never reads it
        try:
            self._renderer.update_scene(data, self._cam_id, scene_option=self._option)
        finally:
            m.geom_group[out] = groups

    # -- the three kinds of image ---------------------------------------------
    def rgb(self, data: mujoco.MjData) -> np.ndarray:
        self._renderer.disable_depth_rendering()
        self._renderer.disable_segmentation_rendering()
        self._update_scene(data)
        return self._renderer.render().copy()

    def depth_m(self, data: mujoco.MjData) -> np.ndarray:
        self._renderer.disable_segmentation_rendering()
        self._renderer.enable_depth_rendering()
        self._update_scene(data)
        depth = self._renderer.render().astype(np.float32, copy=True)
        self._renderer.disable_depth_rendering()
        return depth

    def segmentation_body(self, data: mujoco.MjData) -> np.ndarray:
        """(H, W) int32 body id per pixel, -1 where no geom is seen."""
        self._renderer.disable_depth_rendering()
        self._renderer.enable_segmentation_rendering()
        self._update_scene(data)
        seg = self._renderer.render()
        self._renderer.disable_segmentation_rendering()
        geom_id = seg[:, :, 0].astype(np.int32)
        obj_type = seg[:, :, 1]
        body = np.full(geom_id.shape, -1, dtype=np.int32)
        is_geom = (obj_type == int(mujoco.mjtObj.mjOBJ_GEOM)) & (geom_id >= 0)
        body[is_geom] = self._geom_body[geom_id[is_geom]]
        return body

    def frame(self, data: mujoco.MjData, segmentation: bool = False) -> Frame:
        return Frame(
            rgb=self.rgb(data),
            depth_m=self.depth_m(data),
            segmentation_body=self.segmentation_body(data) if segmentation else None,
            time_s=float(data.time),
        )

    # -- lifetime ------------------------------------------------------------
    def close(self) -> None:
        if self._renderer is not None:
            # Held as at the start: a stop cut inside mujoco's GLContext.free, after the context was destroyed
            # but before it was forgotten, had the finalisers destroy it again (EGL_BAD_CONTEXT on stderr).
            with stops_held():
                self._renderer.close()
                self._renderer = None  # type: ignore[assignment]

    def __enter__(self) -> "CameraRenderer":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
