"""Off-screen rendering of a scene camera: RGB, depth in metres, segmentation.

One :class:`CameraRenderer` per camera and resolution; it owns a MuJoCo
``Renderer`` (an OpenGL context) and must be closed, which ``with`` does.
Collision geoms (group 0) are hidden, as robosuite hides them, so frames show
the visual meshes only.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

HIDDEN_GEOM_GROUPS = (0,)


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

    def __init__(self, model: mujoco.MjModel, camera: str, width_px: int, height_px: int) -> None:
        if mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera) < 0:
            raise ValueError(f"model has no camera {camera!r}")
        self.model = model
        self.camera = camera
        self.width_px = width_px
        self.height_px = height_px
        # The offscreen buffer must hold the frame.
        model.vis.global_.offwidth = max(model.vis.global_.offwidth, width_px)
        model.vis.global_.offheight = max(model.vis.global_.offheight, height_px)
        self._renderer = mujoco.Renderer(model, height=height_px, width=width_px)
        # The table's reflection pass renders the scene twice; without it RGB is ~3x
        # faster in software GL and differs by ~0.2/255 on average.
        self._renderer.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0
        self._option = mujoco.MjvOption()
        for g in HIDDEN_GEOM_GROUPS:
            self._option.geomgroup[g] = 0
        self._geom_body = np.asarray(model.geom_bodyid, dtype=np.int32)

    # -- the three kinds of image ---------------------------------------------
    def rgb(self, data: mujoco.MjData) -> np.ndarray:
        self._renderer.disable_depth_rendering()
        self._renderer.disable_segmentation_rendering()
        self._renderer.update_scene(data, self.camera, scene_option=self._option)
        return self._renderer.render().copy()

    def depth_m(self, data: mujoco.MjData) -> np.ndarray:
        self._renderer.disable_segmentation_rendering()
        self._renderer.enable_depth_rendering()
        self._renderer.update_scene(data, self.camera, scene_option=self._option)
        depth = self._renderer.render().astype(np.float32, copy=True)
        self._renderer.disable_depth_rendering()
        return depth

    def segmentation_body(self, data: mujoco.MjData) -> np.ndarray:
        """(H, W) int32 body id per pixel, -1 where no geom is seen."""
        self._renderer.disable_depth_rendering()
        self._renderer.enable_segmentation_rendering()
        self._renderer.update_scene(data, self.camera, scene_option=self._option)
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
            self._renderer.close()
            self._renderer = None  # type: ignore[assignment]

    def __enter__(self) -> "CameraRenderer":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
