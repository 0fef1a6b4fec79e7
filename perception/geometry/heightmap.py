"""Top-down heightmap: a calibrated RGB-D reprojection of one camera onto a world grid.

As in Transporter Networks (ravens' ``utils.get_heightmap``): every depth pixel
is back-projected to a world point through the calibrated camera, and the
points are binned into a regular grid over the workspace, keeping the highest
point of each cell. A network that looks at this view instead of the camera
image sees (nearly) the same picture when the camera is moved and
recalibrated, and a rotation of the world about the vertical axis is an exact
rotation of the picture (:func:`rigid_transform_2d`, :func:`warp_heightmap`).

Frames and conventions:

- World frame: z up, metres. The grid covers ``x_range_m`` x ``y_range_m`` of
  the world's xy-plane (:class:`HeightmapSpec`); heights are stored relative to
  the floor (the table top): ``height_m = clip(z_world - floor_z_m, 0,
  max_height_m)``.
- Image layout, a view from above, not mirrored: world +x points up the image,
  world +y points left (so a robot at -x is at the bottom). The heightmap has
  (H, W) = (x cells, y cells).
- Pixels ``uv`` as in :mod:`perception.geometry.camera` (OpenCV): u = column (right),
  v = row (down), the *centre* of cell (row r, column c) at (u, v) = (c, r)::

      x_world(v) = x1 - (v + 0.5) * cell_m        y_world(u) = y1 - (u + 0.5) * cell_m

  with (x0, x1) = ``x_range_m`` and (y0, y1) = ``y_range_m``. Cell (r, c) holds
  the points with x in (x1 - (r+1) cell, x1 - r cell] and y in
  (y1 - (c+1) cell, y1 - c cell].
- Angles: ``angle_rad`` is a rotation about the world +z axis (counter-clockwise
  seen from above). Because the layout is not mirrored, it is also a
  counter-clockwise rotation of the picture on screen, the sense of
  ``cv2.getRotationMatrix2D``.

Filling: cells that no camera point reached (sampling holes where camera pixels
are sparser than cells, occlusion shadows behind tall objects, the part of the
grid outside the camera's view) take the height and colour of the nearest
observed cell (Euclidean distance in cells; OpenCV's 5x5 chamfer
``cv2.distanceTransformWithLabels``, exact to within ~0.25 cell), so the
network sees no speckle. :attr:`Heightmap.observed` says which cells were
measured. Sampling holes (a cell or two wide) vanish without growing objects
the way a max filter would; an occlusion shadow (behind a tall object, away
from the camera) is split between the object's top and the table beyond it, so
a 13 cm peg seen ~20 degrees off vertical looks ~2 cm longer on its far side
(measured in the nut assembly scene at 128x128).

Every function is pure (numpy in, numpy out) and knows nothing of a simulator.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import cv2
import numpy as np


class HeightmapError(ValueError):
    """Heightmap inputs are invalid (shape, dtype, finiteness)."""


class InvalidHeightmapSpec(HeightmapError):
    """A :class:`HeightmapSpec` value is invalid (the message names it)."""


Interpolation = Literal["nearest", "linear"]
_CV_INTERPOLATION: dict[str, int] = {"nearest": cv2.INTER_NEAREST, "linear": cv2.INTER_LINEAR}


def _finite_pair(name: str, value: tuple[float, float]) -> tuple[float, float]:
    try:
        lo, hi = (float(v) for v in value)
    except (TypeError, ValueError):
        raise InvalidHeightmapSpec(f"{name} must be a pair (min, max) of metres, got {value!r}") from None
    if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
        raise InvalidHeightmapSpec(f"{name} must be finite with min < max, got {value!r}")
    return lo, hi


@dataclass(frozen=True)
class HeightmapSpec:
    """The world grid a heightmap covers.

    Attributes:
        x_range_m: (x0, x1) world-frame workspace bounds along x, metres.
        y_range_m: (y0, y1) world-frame workspace bounds along y, metres.
        cell_m: side of one square cell, metres; each range must be a whole
            number of cells.
        floor_z_m: world z of the floor (table top), metres; heights are stored
            relative to it.
        max_height_m: heights are clipped to [0, max_height_m].
        ceiling_m: points higher than this above the floor are left out, or None to keep every
            point: seen from above, an arm parked over the workspace would hide what the camera
            sees under it (a nut's handle beneath the gripper, seen from the side).
        max_depth_step_m: depth pixels further than this from the median of their 3x3
            neighbourhood are left out, or None to keep them: at an object's edge a pixel may
            mix foreground and background depth (a "flying pixel", as depth cameras and
            multisampled renders give), a phantom point between the two that would stand in
            the heightmap as a small object.
    """

    x_range_m: tuple[float, float]
    y_range_m: tuple[float, float]
    cell_m: float
    floor_z_m: float
    max_height_m: float = 0.3
    ceiling_m: float | None = None
    max_depth_step_m: float | None = None

    def __post_init__(self) -> None:
        x = _finite_pair("x_range_m", self.x_range_m)
        y = _finite_pair("y_range_m", self.y_range_m)
        object.__setattr__(self, "x_range_m", x)
        object.__setattr__(self, "y_range_m", y)
        for name in ("cell_m", "floor_z_m", "max_height_m"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)) \
                    or not math.isfinite(float(value)):
                raise InvalidHeightmapSpec(f"{name} must be a finite number of metres, got {value!r}")
            object.__setattr__(self, name, float(value))
        if self.cell_m <= 0.0:
            raise InvalidHeightmapSpec(f"cell_m must be positive, got {self.cell_m!r}")
        if self.max_height_m <= 0.0:
            raise InvalidHeightmapSpec(f"max_height_m must be positive, got {self.max_height_m!r}")
        for name in ("ceiling_m", "max_depth_step_m"):
            c = getattr(self, name)
            if c is None:
                continue
            if isinstance(c, bool) or not isinstance(c, (int, float)) or not math.isfinite(float(c)) or c <= 0:
                raise InvalidHeightmapSpec(f"{name} must be a positive number of metres or None, got {c!r}")
            object.__setattr__(self, name, float(c))
        for name, (lo, hi) in (("x_range_m", x), ("y_range_m", y)):
            n = (hi - lo) / self.cell_m
            if abs(n - round(n)) > 1e-6 * max(1.0, n):
                raise InvalidHeightmapSpec(
                    f"{name} {(lo, hi)} is not a whole number of cells of {self.cell_m} m "
                    f"({n:.4f} cells); widen it to {round(math.ceil(n) * self.cell_m, 9)} m")

    @property
    def shape_hw(self) -> tuple[int, int]:
        """(H, W): cells along x (rows) and along y (columns)."""
        (x0, x1), (y0, y1) = self.x_range_m, self.y_range_m
        return int(round((x1 - x0) / self.cell_m)), int(round((y1 - y0) / self.cell_m))


@dataclass(frozen=True)
class Heightmap:
    """One top-down view (layout in the module docstring).

    Attributes:
        height_m: (H, W) float32 height above ``spec.floor_z_m``, metres, in
            [0, spec.max_height_m]; unobserved cells filled from the nearest
            observed one.
        rgb: (H, W, 3) uint8 colour of the point that set each cell's height
            (filled alike), or ``None`` when built without colour.
        observed: (H, W) bool, True where a camera point fell in the cell
            (before filling).
        spec: the grid.
    """

    height_m: np.ndarray
    rgb: np.ndarray | None
    observed: np.ndarray
    spec: HeightmapSpec

    def __post_init__(self) -> None:
        hw = self.spec.shape_hw
        if self.height_m.shape != hw:
            raise HeightmapError(f"height_m must have shape {hw}, got {self.height_m.shape}")
        if self.observed.shape != hw:
            raise HeightmapError(f"observed must have shape {hw}, got {self.observed.shape}")
        if self.rgb is not None and self.rgb.shape != (*hw, 3):
            raise HeightmapError(f"rgb must have shape {(*hw, 3)}, got {self.rgb.shape}")

    @property
    def observed_fraction(self) -> float:
        """Fraction of cells that a camera point reached."""
        return float(self.observed.mean())


# -- grid coordinates ----------------------------------------------------------


def world_to_heightmap_uv(points_xy_world: np.ndarray, spec: HeightmapSpec) -> np.ndarray:
    """World xy -> heightmap pixel coordinates (continuous; cell centres at integers).

    Args:
        points_xy_world: (N, 2) or (2,) world x, y, metres (z, if given as (N, 3), is ignored).
    Returns:
        (N, 2) float64 (u, v): u = column, v = row. Points outside the grid map
        outside [-0.5, W - 0.5) x [-0.5, H - 0.5); nothing is clipped.
    """
    p = np.asarray(points_xy_world, dtype=np.float64)
    p = p.reshape(-1, p.shape[-1])[:, :2]
    u = (spec.y_range_m[1] - p[:, 1]) / spec.cell_m - 0.5
    v = (spec.x_range_m[1] - p[:, 0]) / spec.cell_m - 0.5
    return np.stack([u, v], axis=1)


def heightmap_uv_to_world_xy(uv: np.ndarray, spec: HeightmapSpec) -> np.ndarray:
    """Heightmap pixel coordinates -> world xy, metres (the inverse of :func:`world_to_heightmap_uv`).

    Args:
        uv: (N, 2) or (2,) (u = column, v = row), cell centres at integers.
    Returns:
        (N, 2) float64 world (x, y).
    """
    uv = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
    x = spec.x_range_m[1] - (uv[:, 1] + 0.5) * spec.cell_m
    y = spec.y_range_m[1] - (uv[:, 0] + 0.5) * spec.cell_m
    return np.stack([x, y], axis=1)


def heightmap_point_world(uv: np.ndarray, heightmap: Heightmap) -> np.ndarray:
    """World xyz of heightmap pixels: the inverse used to turn a predicted pixel into a 3D point.

    x and y come from the continuous ``uv`` (:func:`heightmap_uv_to_world_xy`);
    z = ``floor_z_m`` + the height of the *nearest* cell (the one containing
    ``uv``). Nearest, not bilinear: heights jump at object edges and an
    interpolated height there would be a surface that does not exist.

    Args:
        uv: (N, 2) or (2,) heightmap pixel coordinates.
    Returns:
        (N, 3) float64 world points, metres; NaN rows for pixels outside the grid.
    """
    spec = heightmap.spec
    uv = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
    h, w = spec.shape_hw
    out = np.full((uv.shape[0], 3), np.nan)
    with np.errstate(invalid="ignore"):
        inside = (np.isfinite(uv).all(axis=1) & (uv[:, 0] >= -0.5) & (uv[:, 0] < w - 0.5)
                  & (uv[:, 1] >= -0.5) & (uv[:, 1] < h - 0.5))
    if inside.any():
        c = np.clip(np.floor(uv[inside, 0] + 0.5).astype(np.int64), 0, w - 1)
        r = np.clip(np.floor(uv[inside, 1] + 0.5).astype(np.int64), 0, h - 1)
        out[inside, :2] = heightmap_uv_to_world_xy(uv[inside], spec)
        out[inside, 2] = spec.floor_z_m + heightmap.height_m[r, c].astype(np.float64)
    return out


# -- reprojection --------------------------------------------------------------


def _pixel_rays_cam(K: np.ndarray, height_px: int, width_px: int) -> tuple[np.ndarray, np.ndarray]:
    """Viewing rays in the camera frame with z = 1: x (h, w) and y (h, 1), broadcastable."""
    fx, fy, cx, cy, s = K[0, 0], K[1, 1], K[0, 2], K[1, 2], K[0, 1]
    y = ((np.arange(height_px, dtype=np.float64) - cy) / fy)[:, None]
    x = (np.arange(width_px, dtype=np.float64) - cx)[None, :] / fx - (s / fx) * y
    return x, y


def fill_nearest(observed: np.ndarray, *images: np.ndarray) -> tuple[np.ndarray, ...]:
    """Fill unobserved cells of each image from the nearest observed cell.

    Args:
        observed: (H, W) bool.
        images: arrays of shape (H, W) or (H, W, C); unchanged where observed.
    Returns:
        The filled copies, in order. With no observed cell they are returned
        unchanged (copies).
    """
    if observed.all() or not observed.any():
        return tuple(im.copy() for im in images)
    src = np.where(observed, 0, 1).astype(np.uint8)
    _, labels = cv2.distanceTransformWithLabels(src, cv2.DIST_L2, 5, labelType=cv2.DIST_LABEL_PIXEL)
    # With DIST_LABEL_PIXEL each zero (observed) cell is its own label, 1, 2, ... in raster order.
    source_flat = np.flatnonzero(observed)[labels.ravel() - 1]
    h, w = observed.shape
    return tuple(im.reshape(h * w, -1)[source_flat].reshape(im.shape) for im in images)


def heightmap_from_rgbd(depth_m: np.ndarray, K: np.ndarray, T_world_cam: np.ndarray, spec: HeightmapSpec,
                        rgb: np.ndarray | None = None) -> Heightmap:
    """Reproject one pinhole camera's depth (and colour) image into a top-down heightmap.

    Every pixel with finite positive depth is back-projected through ``K`` and
    ``T_world_cam``; points whose xy falls outside the grid are dropped; each
    cell keeps its highest point (and that point's colour); the rest are filled
    (module docstring).

    Args:
        depth_m: (h, w) z in the camera frame, metres (MuJoCo's depth renderer).
        K: (3, 3) intrinsics (OpenCV), pixels.
        T_world_cam: (4, 4) pose of the OpenCV camera frame (x right, y down,
            z forward) in the world, metres.
        spec: the grid.
        rgb: optional (h, w, 3) uint8 colour image registered with ``depth_m``.
    Returns:
        A :class:`Heightmap`.
    """
    depth = np.asarray(depth_m)
    if depth.ndim != 2:
        raise HeightmapError(f"depth_m must be an (h, w) image, got shape {depth.shape}")
    K = np.asarray(K, dtype=np.float64)
    T = np.asarray(T_world_cam, dtype=np.float64)
    if (K.shape != (3, 3) or not np.all(np.isfinite(K)) or K[0, 0] <= 0 or K[1, 1] <= 0
            or not np.array_equal(K[2], [0.0, 0.0, 1.0]) or K[1, 0] != 0.0):
        raise HeightmapError("K must be a finite 3x3 intrinsic matrix [[fx, s, cx], [0, fy, cy], [0, 0, 1]] "
                             f"with positive focal lengths, got {K.tolist()}")
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise HeightmapError(f"T_world_cam must be a finite 4x4 matrix, got shape {T.shape}")
    if rgb is not None:
        rgb = np.asarray(rgb)
        if rgb.shape != (*depth.shape, 3) or rgb.dtype != np.uint8:
            raise HeightmapError(f"rgb must be uint8 of shape {(*depth.shape, 3)} to match depth_m, "
                                 f"got {rgb.dtype} {rgb.shape}")
    hh, ww = spec.shape_hw
    ih, iw = depth.shape

    # World point = R (z * [x, y, 1]) + t per pixel, one coordinate at a time, on the whole image.
    z = depth.astype(np.float64)
    if spec.max_depth_step_m is not None:  # flying pixels at depth edges: not a surface
        finite = np.where(np.isfinite(depth) & (depth > 0), depth, 0.0).astype(np.float32)
        z = np.where(np.abs(finite - cv2.medianBlur(finite, 3)) > spec.max_depth_step_m, np.nan, z)
    x_ray, y_ray = _pixel_rays_cam(K, ih, iw)
    R, t = T[:3, :3], T[:3, 3]
    with np.errstate(invalid="ignore", over="ignore"):  # NaN / inf depths, dropped by ``valid``
        valid = np.flatnonzero(np.isfinite(z) & (z > 0.0))
        px, py, pz = ((((R[k, 0] * x_ray + R[k, 1] * y_ray + R[k, 2]) * z).ravel()[valid] + t[k]) for k in range(3))

    row = np.floor((spec.x_range_m[1] - px) / spec.cell_m).astype(np.int64)
    col = np.floor((spec.y_range_m[1] - py) / spec.cell_m).astype(np.int64)
    keep = (row >= 0) & (row < hh) & (col >= 0) & (col < ww)
    if spec.ceiling_m is not None:
        keep &= pz - spec.floor_z_m <= spec.ceiling_m
    cell = (row * ww + col)[keep]
    height = np.clip(pz[keep] - spec.floor_z_m, 0.0, spec.max_height_m)

    # Highest point per cell: sort by (cell, height) with one float key (the height term
    # is in [0, 0.5], so it only orders points inside a cell), keep the last of each run.
    order = np.argsort(cell + height * (0.5 / spec.max_height_m))
    cell_sorted = cell[order]
    last = np.ones(cell_sorted.shape[0], dtype=bool)
    last[:-1] = cell_sorted[1:] != cell_sorted[:-1]
    winners = order[last]
    winner_cells = cell[winners]

    height_flat = np.zeros(hh * ww, dtype=np.float32)
    height_flat[winner_cells] = height[winners]
    observed_flat = np.zeros(hh * ww, dtype=bool)
    observed_flat[winner_cells] = True
    observed = observed_flat.reshape(hh, ww)
    images = [height_flat.reshape(hh, ww)]
    if rgb is not None:
        rgb_flat = np.zeros((hh * ww, 3), dtype=np.uint8)
        rgb_flat[winner_cells] = rgb.reshape(-1, 3)[valid[keep][winners]]
        images.append(rgb_flat.reshape(hh, ww, 3))
    filled = fill_nearest(observed, *images)
    return Heightmap(height_m=filled[0], rgb=filled[1] if rgb is not None else None,
                     observed=observed, spec=spec)


# -- exact augmentation ----------------------------------------------------------


def rigid_transform_2d(angle_rad: float, shift_px: tuple[float, float] | np.ndarray,
                       center_uv: tuple[float, float] | np.ndarray) -> np.ndarray:
    """(2, 3) affine map of heightmap pixels: rotate about ``center_uv``, then shift.

    ``uv' = Rot(angle) (uv - center) + center + shift``. In a heightmap this is
    the picture of the world rotated by ``angle_rad`` about the vertical line
    through the cell at ``center_uv`` (counter-clockwise seen from above) and
    moved by ``shift_px`` = (du, dv) cells, i.e. by (dx, dy) = (-dv, -du) *
    cell_m in the world. The matrix is the one ``cv2.getRotationMatrix2D``
    returns for the angle in degrees, plus the shift.

    Returns:
        (2, 3) float64 A with ``[u', v'] = A @ [u, v, 1]``.
    """
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    cu, cv = (float(v) for v in np.asarray(center_uv, dtype=np.float64).reshape(2))
    du, dv = (float(v) for v in np.asarray(shift_px, dtype=np.float64).reshape(2))
    rot = np.array([[c, s], [-s, c]])
    A = np.empty((2, 3))
    A[:, :2] = rot
    A[:, 2] = np.array([cu, cv]) - rot @ np.array([cu, cv]) + np.array([du, dv])
    return A


def transform_uv(uv: np.ndarray, A: np.ndarray) -> np.ndarray:
    """Apply a (2, 3) affine map to pixels: labels move with :func:`warp_heightmap`.

    Args:
        uv: (N, 2) or (2,) pixel coordinates.
    Returns:
        (N, 2) float64.
    """
    uv = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
    A = np.asarray(A, dtype=np.float64)
    return uv @ A[:, :2].T + A[:, 2]


def warp_image(image: np.ndarray, A: np.ndarray, interpolation: Interpolation = "nearest",
               border_value: float = 0.0) -> np.ndarray:
    """``cv2.warpAffine`` of an (H, W) or (H, W, C) array by a :func:`rigid_transform_2d` map.

    The pixel at ``uv`` lands at :func:`transform_uv` (uv, A); cells that come
    from outside the image take ``border_value``. Bool arrays are warped with
    nearest interpolation whatever ``interpolation`` says.
    """
    if interpolation not in _CV_INTERPOLATION:
        raise HeightmapError(f"interpolation must be one of {sorted(_CV_INTERPOLATION)}, got {interpolation!r}")
    A = np.asarray(A, dtype=np.float64)
    if A.shape != (2, 3) or not np.all(np.isfinite(A)):
        raise HeightmapError(f"A must be a finite (2, 3) affine matrix, got shape {A.shape}")
    h, w = image.shape[:2]
    if image.dtype == bool:
        out = cv2.warpAffine(image.astype(np.uint8), A, (w, h), flags=cv2.INTER_NEAREST,
                             borderMode=cv2.BORDER_CONSTANT, borderValue=float(bool(border_value)))
        return out.astype(bool)
    return cv2.warpAffine(image, A, (w, h), flags=_CV_INTERPOLATION[interpolation],
                          borderMode=cv2.BORDER_CONSTANT, borderValue=border_value)


def warp_heightmap(heightmap: Heightmap, A: np.ndarray, interpolation: Interpolation = "nearest") -> Heightmap:
    """Warp every channel of a heightmap by the same (2, 3) map (an exact augmentation).

    Height uses ``interpolation`` (default nearest: every warped height is a
    measured one and object edges stay sharp; "linear" smooths them), colour
    the same, ``observed`` always nearest. Cells that come from outside the
    grid are floor: height 0, colour black, not observed. Move labels with
    :func:`transform_uv` and the same ``A``.
    """
    rgb = None if heightmap.rgb is None else warp_image(heightmap.rgb, A, interpolation, 0.0)
    return Heightmap(
        height_m=warp_image(heightmap.height_m, A, interpolation, 0.0),
        rgb=rgb,
        observed=warp_image(heightmap.observed, A, "nearest", 0.0),
        spec=heightmap.spec,
    )
