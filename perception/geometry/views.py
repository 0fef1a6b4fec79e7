"""What the network looks at: the camera image (the thesis) or a calibrated top-down heightmap.

A :class:`ViewSpec` names the view and its channels; :func:`render_view` turns
one observation (RGB, depth, the calibrated camera) into the network's input
image, and the keypoint maps go both ways:

- :func:`world_to_view_uv`: world keypoints -> view pixels (training labels);
- :func:`view_to_camera_uv`: predicted view pixels -> camera pixels, which the
  loop back-projects with depth as it does any policy's (so back-projection stays
  calibrated whichever view the network saw).

``camera`` view: the frame as rendered; channels ``rgb`` and/or ``depth``
(camera-frame z, scaled from ``depth_range_m`` to 0..255). ``heightmap`` view
(:mod:`perception.geometry.heightmap`): every depth pixel reprojected through the
calibrated camera onto a world grid; channels ``height`` (above the floor,
0..``max_height_m`` -> 0..255), ``low`` (the same with every point above
``low_ceiling_m`` left out: what lies under the hand, its fingers round a handle)
and/or ``rgb``. In the heightmap a moved and
recalibrated camera gives nearly the same image, and rotations and shifts of
the world are exact image warps; ``height`` alone ignores light, colours and
textures by construction.

Every view is an (H, W, C) uint8 array, channels in the order of
``ViewSpec.channels`` (``rgb`` counts three). Pure functions: numpy in, numpy out.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from perception.geometry.camera import CameraModel
from perception.geometry.heightmap import (
    Heightmap,
    HeightmapSpec,
    heightmap_from_rgbd,
    heightmap_point_world,
    world_to_heightmap_uv,
)

VIEW_KINDS = ("camera", "heightmap")
_CHANNELS = {"camera": ("rgb", "depth"), "heightmap": ("rgb", "height", "low")}


class ViewError(ValueError):
    """A view spec is invalid, or an observation lacks what the view needs."""


@dataclass(frozen=True)
class ViewSpec:
    """The network's input.

    Attributes:
        kind: "camera" (the perception camera's image, as in the thesis) or "heightmap" (a calibrated
            top-down reprojection of its depth).
        channels: the images stacked as input channels, in order: "rgb" (3), "depth" (camera view) or
            "height" (heightmap view).
        heightmap: the grid of a heightmap view.
        depth_range_m: (near, far) camera-frame depth mapped to 0..255 in a camera view's depth channel.
        low_ceiling_m: the "low" channel's ceiling above the floor: seen from above, the hand hides its
            own fingers; below it they show (open or closed round a handle).
    """

    kind: str = "camera"
    channels: tuple[str, ...] = ("rgb",)
    heightmap: HeightmapSpec | None = None
    depth_range_m: tuple[float, float] = (0.4, 1.4)
    low_ceiling_m: float = 0.06

    def __post_init__(self) -> None:
        if self.kind not in VIEW_KINDS:
            raise ViewError(f"view kind must be one of {VIEW_KINDS}, got {self.kind!r}")
        channels = tuple(self.channels)
        object.__setattr__(self, "channels", channels)
        allowed = _CHANNELS[self.kind]
        if not channels or len(set(channels)) != len(channels) or not set(channels) <= set(allowed):
            raise ViewError(f"a {self.kind} view's channels must be distinct names from {allowed}, got {channels!r}")
        if self.kind == "heightmap" and self.heightmap is None:
            raise ViewError("a heightmap view needs its grid (ViewSpec.heightmap)")
        near, far = (float(v) for v in self.depth_range_m)
        if not 0 <= near < far:
            raise ViewError(f"depth_range_m must be (near, far) with 0 <= near < far, got {self.depth_range_m!r}")
        if not self.low_ceiling_m > 0:
            raise ViewError(f"low_ceiling_m must be positive, got {self.low_ceiling_m!r}")

    @property
    def num_channels(self) -> int:
        return sum(3 if c == "rgb" else 1 for c in self.channels)

    @property
    def is_camera_rgb(self) -> bool:
        """The thesis's input: the camera's RGB image and nothing else."""
        return self.kind == "camera" and self.channels == ("rgb",)

    def input_hw(self, camera_hw: tuple[int, int]) -> tuple[int, int]:
        """(H, W) of the view for a camera of ``camera_hw``."""
        return tuple(camera_hw) if self.kind == "camera" else self.heightmap.shape_hw  # type: ignore[union-attr]

    def as_dict(self) -> dict[str, Any]:
        hm = self.heightmap
        return {"kind": self.kind, "channels": list(self.channels), "depth_range_m": list(self.depth_range_m),
                "low_ceiling_m": self.low_ceiling_m,
                "heightmap": None if hm is None else {"x_range_m": list(hm.x_range_m), "y_range_m": list(hm.y_range_m),
                                                       "cell_m": hm.cell_m, "floor_z_m": hm.floor_z_m,
                                                       "max_height_m": hm.max_height_m, "ceiling_m": hm.ceiling_m,
                                                       "max_depth_step_m": hm.max_depth_step_m}}

    @classmethod
    def from_dict(cls, raw: Mapping[str, Any] | None) -> ViewSpec:
        """The spec from :meth:`as_dict` (None: the thesis's camera RGB view, what older checkpoints used)."""
        if raw is None:
            return cls()
        hm = raw.get("heightmap")
        return cls(kind=str(raw["kind"]), channels=tuple(raw["channels"]),
                   heightmap=None if hm is None else HeightmapSpec(
                       x_range_m=tuple(hm["x_range_m"]), y_range_m=tuple(hm["y_range_m"]), cell_m=hm["cell_m"],
                       floor_z_m=hm["floor_z_m"], max_height_m=hm.get("max_height_m", 0.3),
                       ceiling_m=hm.get("ceiling_m"), max_depth_step_m=hm.get("max_depth_step_m")),
                   depth_range_m=tuple(raw.get("depth_range_m", (0.4, 1.4))),
                   low_ceiling_m=float(raw.get("low_ceiling_m", 0.06)))


@dataclass(frozen=True)
class View:
    """One observation as the network sees it.

    Attributes:
        image: (H, W, C) uint8, channels as the spec orders them.
        heightmap: the heightmap it was made from (heightmap view), else None.
    """

    image: np.ndarray
    heightmap: Heightmap | None = None


def _to_u8(x: np.ndarray, lo: float, hi: float) -> np.ndarray:
    return np.clip(np.rint((np.nan_to_num(x, nan=hi, posinf=hi, neginf=lo) - lo) * (255.0 / (hi - lo))),
                   0, 255).astype(np.uint8)


def render_view(spec: ViewSpec, rgb: np.ndarray | None, depth_m: np.ndarray | None,
                camera: CameraModel | None) -> View:
    """The network's input for one frame.

    Args:
        rgb: (h, w, 3) uint8 camera image (needed for an "rgb" channel).
        depth_m: (h, w) float camera-frame depth, metres (needed for "depth" and every heightmap view).
        camera: the calibrated camera (needed for a heightmap view).
    """
    if "rgb" in spec.channels and rgb is None:
        raise ViewError("the view has an rgb channel but the observation has no RGB image")
    if spec.kind == "camera":
        parts = []
        for c in spec.channels:
            if c == "rgb":
                parts.append(np.asarray(rgb, np.uint8))
            else:
                if depth_m is None:
                    raise ViewError("the view has a depth channel but the observation has no depth image")
                parts.append(_to_u8(np.asarray(depth_m, np.float64), *spec.depth_range_m)[..., None])
        return View(np.ascontiguousarray(np.concatenate(parts, axis=-1)))
    if depth_m is None or camera is None:
        raise ViewError("a heightmap view needs the depth image and the calibrated camera")
    hm = heightmap_from_rgbd(depth_m, camera.K, camera.T_world_cam, spec.heightmap,
                             rgb=rgb if "rgb" in spec.channels else None)
    parts = []
    for c in spec.channels:
        if c == "rgb":
            parts.append(hm.rgb)
        elif c == "height":
            parts.append(_to_u8(hm.height_m, 0.0, hm.spec.max_height_m)[..., None])
        else:
            low = replace(spec.heightmap, ceiling_m=spec.low_ceiling_m, max_height_m=spec.low_ceiling_m)
            parts.append(_to_u8(heightmap_from_rgbd(depth_m, camera.K, camera.T_world_cam, low).height_m,
                                0.0, spec.low_ceiling_m)[..., None])
    return View(np.ascontiguousarray(np.concatenate(parts, axis=-1)), hm)


def in_view(spec: ViewSpec, points_world: np.ndarray, uv_view: np.ndarray, camera_hw: tuple[int, int]) -> np.ndarray:
    """(K,) whether world points can appear in the view at all: inside its image and, for a heightmap,
    not above its ceiling (a nut lifted in the hand is in the camera's frame but not in the heightmap)."""
    h, w = spec.input_hw(camera_hw)
    uv = np.asarray(uv_view, np.float64).reshape(-1, 2)
    ok = np.isfinite(uv).all(1) & (uv[:, 0] > -0.5) & (uv[:, 0] < w - 0.5) & (uv[:, 1] > -0.5) & (uv[:, 1] < h - 0.5)
    if spec.kind == "heightmap" and spec.heightmap.ceiling_m is not None:
        z = np.asarray(points_world, np.float64).reshape(-1, 3)[:, 2]
        ok &= z - spec.heightmap.floor_z_m <= spec.heightmap.ceiling_m
    return ok


def world_to_view_uv(spec: ViewSpec, points_world: np.ndarray, camera: CameraModel) -> np.ndarray:
    """(K, 3) world points -> (K, 2) view pixels (the camera's projection, or the heightmap cell of x, y)."""
    p = np.asarray(points_world, dtype=np.float64).reshape(-1, 3)
    if spec.kind == "camera":
        return camera.project(p)[0]
    return world_to_heightmap_uv(p[:, :2], spec.heightmap)


def view_to_world(spec: ViewSpec, uv_view: np.ndarray, view: View, camera: CameraModel,
                  plane_z_m: np.ndarray, window_px: int = 1) -> np.ndarray:
    """(K, 2) heightmap pixels -> (K, 3) world points: x, y from the pixel, z the highest surface within
    ``window_px`` cells of it (so a pixel a cell off a peg's top still gets the top), or ``plane_z_m`` (K,)
    where that is finite (a keypoint with no surface of its own, e.g. a nut's hole)."""
    if spec.kind != "heightmap" or view.heightmap is None:
        raise ViewError("only a heightmap view maps its pixels to world points by itself")
    uv = np.asarray(uv_view, np.float64).reshape(-1, 2)
    p = heightmap_point_world(uv, view.heightmap)
    hm = view.heightmap
    h, w = hm.spec.shape_hw
    for i in np.flatnonzero(np.isfinite(p[:, 2])):
        c, r = np.floor(uv[i] + 0.5).astype(int)
        patch = hm.height_m[max(r - window_px, 0):r + window_px + 1, max(c - window_px, 0):c + window_px + 1]
        p[i, 2] = hm.spec.floor_z_m + float(patch.max())
    z = np.asarray(plane_z_m, dtype=np.float64).reshape(-1)
    p[:, 2] = np.where(np.isfinite(z) & np.isfinite(p[:, 2]), z, p[:, 2])
    return p


def view_to_camera_uv(spec: ViewSpec, uv_view: np.ndarray, view: View, camera: CameraModel,
                      plane_z_m: np.ndarray) -> np.ndarray:
    """(K, 2) view pixels -> (K, 2) camera pixels (identity for a camera view); NaN stays NaN."""
    uv = np.asarray(uv_view, dtype=np.float64).reshape(-1, 2)
    if spec.kind == "camera":
        return uv.copy()
    return camera.project(view_to_world(spec, uv, view, camera, plane_z_m))[0]
