"""Pinhole camera model in OpenCV's conventions, and the maths around it.

Frames and conventions (the same as OpenCV's):

- Camera frame ``cam``: x right, y down, z forward (the optical axis). MuJoCo's
  cameras look down their -z axis with y up; :func:`T_world_cam_from_mujoco`
  converts.
- Pixels ``uv``: u to the right (column), v down (row), the *centre* of pixel
  (row r, column c) at (u, v) = (c, r). MuJoCo/OpenGL put pixel edges at
  integers, so the principal point of an ideal camera is ((w-1)/2, (h-1)/2).
- Depth ``depth_m``: z in the camera frame (distance along the optical axis),
  metres, as MuJoCo's depth renderer returns it.
- ``T_a_b``: 4x4 homogeneous transform of frame b expressed in frame a, so
  ``p_a = T_a_b @ p_b``.

Every function here is pure (numpy in, numpy out) and knows nothing of a
simulator.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

# MuJoCo camera frame (x right, y up, -z forward) -> OpenCV camera frame.
R_MJCAM_CVCAM = np.diag([1.0, -1.0, -1.0])


class CameraModelError(ValueError):
    """A camera model's parameters are invalid (shape, sign, finiteness)."""


def intrinsics_from_fovy(fovy_deg: float, width_px: int, height_px: int) -> np.ndarray:
    """The 3x3 intrinsic matrix K of a MuJoCo camera.

    MuJoCo's ``fovy`` is the vertical field of view in degrees; pixels are
    square, so fx = fy = (height / 2) / tan(fovy / 2).

    Returns:
        (3, 3) float64 K with the principal point at ((w-1)/2, (h-1)/2).
    """
    if not 0.0 < fovy_deg < 180.0:
        raise CameraModelError(f"fovy must be in (0, 180) degrees, got {fovy_deg}")
    if width_px <= 0 or height_px <= 0:
        raise CameraModelError(f"resolution must be positive, got {width_px}x{height_px}")
    f = 0.5 * height_px / math.tan(math.radians(fovy_deg) / 2.0)
    return np.array(
        [[f, 0.0, (width_px - 1) / 2.0], [0.0, f, (height_px - 1) / 2.0], [0.0, 0.0, 1.0]],
        dtype=np.float64,
    )


def T_world_cam_from_mujoco(cam_xpos: np.ndarray, cam_xmat: np.ndarray) -> np.ndarray:
    """OpenCV-convention camera pose from MuJoCo's ``data.cam_xpos``/``cam_xmat``.

    Args:
        cam_xpos: (3,) camera position in the world frame, metres.
        cam_xmat: (9,) or (3, 3) rotation of MuJoCo's camera frame in the world.
    Returns:
        (4, 4) T_world_cam with the camera frame x right, y down, z forward.
    """
    T = np.eye(4)
    T[:3, :3] = np.asarray(cam_xmat, dtype=np.float64).reshape(3, 3) @ R_MJCAM_CVCAM
    T[:3, 3] = np.asarray(cam_xpos, dtype=np.float64)
    return T


def invert_transform(T_a_b: np.ndarray) -> np.ndarray:
    """T_b_a from T_a_b (rigid transform, no scale)."""
    R = T_a_b[:3, :3]
    T = np.eye(4)
    T[:3, :3] = R.T
    T[:3, 3] = -R.T @ T_a_b[:3, 3]
    return T


def transform_points(T_a_b: np.ndarray, points_b: np.ndarray) -> np.ndarray:
    """(N, 3) points in frame b -> (N, 3) points in frame a."""
    points_b = np.asarray(points_b, dtype=np.float64).reshape(-1, 3)
    return points_b @ T_a_b[:3, :3].T + T_a_b[:3, 3]


def project(points_world: np.ndarray, K: np.ndarray, T_world_cam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Project world points to pixels (no lens distortion).

    Args:
        points_world: (N, 3) or (3,) points, metres, world frame.
        K: (3, 3) intrinsics.
        T_world_cam: (4, 4) camera pose, OpenCV convention.
    Returns:
        pixels_uv: (N, 2) float64 pixel coordinates (u right, v down).
        depth_m: (N,) z in the camera frame; points with depth_m <= 0 are behind
            the camera and their pixels are NaN.
    """
    p_cam = transform_points(invert_transform(T_world_cam), points_world)
    z = p_cam[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        uvw = p_cam @ K.T
        uv = uvw[:, :2] / uvw[:, 2:3]
    uv[z <= 0] = np.nan
    return uv, z


def back_project(pixels_uv: np.ndarray, depth_m: np.ndarray, K: np.ndarray, T_world_cam: np.ndarray) -> np.ndarray:
    """Pixels plus their depth -> world points (the inverse of :func:`project`).

    Args:
        pixels_uv: (N, 2) or (2,) pixel coordinates (u right, v down).
        depth_m: (N,) or scalar z in the camera frame, metres.
    Returns:
        (N, 3) points in the world frame, metres.
    """
    uv = np.asarray(pixels_uv, dtype=np.float64).reshape(-1, 2)
    z = np.broadcast_to(np.asarray(depth_m, dtype=np.float64).reshape(-1), (uv.shape[0],))
    uv1 = np.concatenate([uv, np.ones((uv.shape[0], 1))], axis=1)
    rays_cam = uv1 @ np.linalg.inv(K).T  # z component is 1
    p_cam = rays_cam * z[:, None]
    return transform_points(T_world_cam, p_cam)


def ray_plane_point(pixels_uv: np.ndarray, plane_z_world_m: float, K: np.ndarray, T_world_cam: np.ndarray) -> np.ndarray:
    """Where each pixel's viewing ray meets the horizontal plane z = ``plane_z_world_m``.

    For keypoints with no surface of their own at the pixel (the centre of a
    nut's hole), depth would give the table behind; the ray through the
    calibrated camera and a known plane gives the point instead.

    Returns:
        (N, 3) world points, metres; NaN where the ray is parallel to the plane
        or meets it behind the camera.
    """
    uv = np.asarray(pixels_uv, dtype=np.float64).reshape(-1, 2)
    uv1 = np.concatenate([uv, np.ones((uv.shape[0], 1))], axis=1)
    dirs_world = (uv1 @ np.linalg.inv(K).T) @ T_world_cam[:3, :3].T
    origin = T_world_cam[:3, 3]
    with np.errstate(divide="ignore", invalid="ignore"):
        s = (plane_z_world_m - origin[2]) / dirs_world[:, 2]
    s = np.where(np.isfinite(s) & (s > 0), s, np.nan)
    return origin + dirs_world * s[:, None]


def sample_depth(depth_m: np.ndarray, pixels_uv: np.ndarray, edge_tolerance_m: float = 0.01,
                 hole_radius_px: int = 3) -> np.ndarray:
    """Depth at sub-pixel locations; NaN outside the image.

    Interpolates *inverse* depth bilinearly between the four surrounding pixel
    centres, which is exact on any plane (1/z is affine in pixel coordinates
    for a planar surface). Where the four depths differ by more than
    ``edge_tolerance_m`` (an object edge), interpolation would invent a
    surface in between, so the nearest pixel's depth is used instead.

    A pixel without a return (depth <= 0 or not finite: a sensor's hole) is never read as a depth: a
    location with one among its four pixels takes the depth of the nearest valid pixel within
    ``hole_radius_px``, and NaN when there is none.

    Args:
        depth_m: (H, W) depth image, metres (z in the camera frame).
        pixels_uv: (N, 2) pixel coordinates, u right, v down.
        hole_radius_px: how far (Chebyshev, px) a location next to a hole looks for a valid pixel.
    Returns:
        (N,) depth in metres.
    """
    uv = np.asarray(pixels_uv, dtype=np.float64).reshape(-1, 2)
    h, w = depth_m.shape
    out = np.full(uv.shape[0], np.nan)
    with np.errstate(invalid="ignore"):
        inside = np.isfinite(uv).all(axis=1) & (uv[:, 0] > -0.5) & (uv[:, 0] < w - 0.5) & (uv[:, 1] > -0.5) & (uv[:, 1] < h - 0.5)
    if not inside.any():
        return out
    u = np.clip(uv[inside, 0], 0.0, w - 1.0)
    v = np.clip(uv[inside, 1], 0.0, h - 1.0)
    c0 = np.minimum(np.floor(u).astype(np.int64), w - 2) if w > 1 else np.zeros_like(u, dtype=np.int64)
    r0 = np.minimum(np.floor(v).astype(np.int64), h - 2) if h > 1 else np.zeros_like(v, dtype=np.int64)
    c1 = np.minimum(c0 + 1, w - 1)
    r1 = np.minimum(r0 + 1, h - 1)
    a, b = u - c0, v - r0
    d = np.asarray(depth_m, dtype=np.float64)
    d00, d01, d10, d11 = d[r0, c0], d[r0, c1], d[r1, c0], d[r1, c1]
    corners = np.stack([d00, d01, d10, d11])
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = (1 - a) * (1 - b) / d00 + a * (1 - b) / d01 + (1 - a) * b / d10 + a * b / d11
        smooth = (corners.max(axis=0) - corners.min(axis=0)) <= edge_tolerance_m
    nearest = d[np.rint(v).astype(np.int64), np.rint(u).astype(np.int64)]
    got = np.where(smooth, 1.0 / inv, nearest)
    holed = ~(np.isfinite(corners) & (corners > 0)).all(axis=0)
    for i in np.flatnonzero(holed):
        got[i] = _nearest_valid_depth(d, u[i], v[i], hole_radius_px)
    out[inside] = got
    return out


def _nearest_valid_depth(depth_m: np.ndarray, u: float, v: float, radius_px: int) -> float:
    """The depth of the valid pixel (> 0, finite) nearest to (u, v) within ``radius_px``; NaN if none."""
    h, w = depth_m.shape
    c, r = int(np.rint(u)), int(np.rint(v))
    r0, r1, c0, c1 = max(0, r - radius_px), min(h, r + radius_px + 1), max(0, c - radius_px), min(w, c + radius_px + 1)
    win = depth_m[r0:r1, c0:c1]
    ok = np.isfinite(win) & (win > 0)
    if not ok.any():
        return float("nan")
    rr, cc = np.nonzero(ok)
    k = int(np.argmin((rr + r0 - v) ** 2 + (cc + c0 - u) ** 2))
    return float(win[rr[k], cc[k]])


def zbuffer_to_depth_m(zbuffer: np.ndarray, near_m: float, far_m: float) -> np.ndarray:
    """OpenGL's non-linear depth buffer in [0, 1] -> z in metres.

    MuJoCo's ``Renderer`` already returns metres; this is the conversion for a
    raw buffer (``mjr_readPixels``).
    """
    z = np.asarray(zbuffer, dtype=np.float64)
    return near_m / (1.0 - z * (1.0 - near_m / far_m))


def rotation_angle_deg(R_a: np.ndarray, R_b: np.ndarray) -> float:
    """Angle of the rotation R_a^T R_b, degrees."""
    c = (np.trace(R_a.T @ R_b) - 1.0) / 2.0
    return math.degrees(math.acos(float(np.clip(c, -1.0, 1.0))))


@dataclass(frozen=True)
class CameraModel:
    """A calibrated camera: intrinsics, distortion, pose and resolution.

    Attributes:
        K: (3, 3) intrinsics, pixels.
        T_world_cam: (4, 4) pose of the OpenCV camera frame in the world, metres.
        width_px, height_px: image size.
        dist_coeffs: (5,) OpenCV distortion (k1, k2, p1, p2, k3); zero for an
            analytic MuJoCo camera. Projection here ignores it (MuJoCo renders
            an ideal pinhole); a measured calibration records what it found.
        name: camera name in the scene.
        source: where it came from ("analytic" or a calibration file).
    """

    K: np.ndarray
    T_world_cam: np.ndarray
    width_px: int
    height_px: int
    dist_coeffs: np.ndarray = field(default_factory=lambda: np.zeros(5))
    name: str = "camera"
    source: str = "analytic"

    def __post_init__(self) -> None:
        K = np.asarray(self.K, dtype=np.float64)
        T = np.asarray(self.T_world_cam, dtype=np.float64)
        if K.shape != (3, 3) or not np.all(np.isfinite(K)) or K[0, 0] <= 0 or K[1, 1] <= 0:
            raise CameraModelError(f"K must be a finite 3x3 matrix with positive focal lengths, got {K.tolist()}")
        if T.shape != (4, 4) or not np.all(np.isfinite(T)):
            raise CameraModelError(f"T_world_cam must be a finite 4x4 matrix, got shape {T.shape}")
        R = T[:3, :3]
        if not np.allclose(R.T @ R, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
            raise CameraModelError("T_world_cam's rotation is not a proper rotation matrix")
        if self.width_px <= 0 or self.height_px <= 0:
            raise CameraModelError(f"resolution must be positive, got {self.width_px}x{self.height_px}")
        object.__setattr__(self, "K", K)
        object.__setattr__(self, "T_world_cam", T)
        object.__setattr__(self, "dist_coeffs", np.asarray(self.dist_coeffs, dtype=np.float64).reshape(-1))

    def project(self, points_world: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return project(points_world, self.K, self.T_world_cam)

    def back_project(self, pixels_uv: np.ndarray, depth_m: np.ndarray) -> np.ndarray:
        return back_project(pixels_uv, depth_m, self.K, self.T_world_cam)

    def in_image(self, pixels_uv: np.ndarray) -> np.ndarray:
        """(N,) bool: pixel centres inside the image (within half a pixel of the border)."""
        uv = np.asarray(pixels_uv, dtype=np.float64).reshape(-1, 2)
        with np.errstate(invalid="ignore"):
            return (
                np.isfinite(uv).all(axis=1)
                & (uv[:, 0] >= -0.5) & (uv[:, 0] < self.width_px - 0.5)
                & (uv[:, 1] >= -0.5) & (uv[:, 1] < self.height_px - 0.5)
            )

    def pixel_size_m(self, depth_m: float) -> float:
        """Width in metres that one pixel covers at ``depth_m``."""
        return depth_m / self.K[0, 0]

    # -- OpenCV FileStorage --------------------------------------------------
    def save(self, path: str | Path, extra: dict[str, float] | None = None) -> Path:
        """Write an OpenCV FileStorage file (YAML or JSON by the suffix)."""
        import cv2

        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.name + ".tmp" + path.suffix)
        fs = cv2.FileStorage(str(tmp), cv2.FILE_STORAGE_WRITE)
        fs.write("camera_name", self.name)
        fs.write("image_width", int(self.width_px))
        fs.write("image_height", int(self.height_px))
        fs.write("camera_matrix", self.K)
        fs.write("distortion_coefficients", self.dist_coeffs.reshape(1, -1))
        fs.write("T_world_cam", self.T_world_cam)
        for key, value in (extra or {}).items():
            fs.write(key, float(value))
        fs.release()
        tmp.replace(path)
        return path

    @classmethod
    def load(cls, path: str | Path) -> "CameraModel":
        """Read a file written by :meth:`save` (or any FileStorage file with these keys).

        A YAML file (what :meth:`save` writes) is read with PyYAML, never by OpenCV's parser: a damaged file
        can crash that parser outright (a segmentation fault, measured on bit-flipped files), where PyYAML
        raises. XML and JSON FileStorage files are read by OpenCV.
        """
        import cv2

        path = Path(path)
        if not path.is_file():
            raise CameraModelError(f"calibration file {path} does not exist")
        if path.stat().st_size == 0:
            raise CameraModelError(f"calibration file {path} is empty (write one with hsim calibrate)")
        head = path.read_bytes()[:64].lstrip()
        if not (head.startswith(b"<") or head.startswith(b"{")):
            return cls._from_fields(path, _read_filestorage_yaml(path))
        try:
            fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
        except (cv2.error, SystemError, ValueError) as exc:  # OpenCV's parser raises SystemError on garbage
            msg = " ".join((getattr(exc, "msg", None) or "").split())[:200]
            raise CameraModelError(f"calibration file {path} is not an OpenCV FileStorage file (YAML, XML or JSON "
                                   f"as hsim calibrate writes){': ' + msg if msg else ''}") from None
        if not fs.isOpened():
            raise CameraModelError(f"calibration file {path} could not be opened by cv2.FileStorage")
        try:
            K = fs.getNode("camera_matrix").mat()
            T = fs.getNode("T_world_cam").mat()
            dist = fs.getNode("distortion_coefficients").mat()
            w = int(fs.getNode("image_width").real())
            h = int(fs.getNode("image_height").real())
            name = fs.getNode("camera_name").string() or "camera"
        except (cv2.error, SystemError, ValueError, OverflowError) as exc:
            raise CameraModelError(f"calibration file {path} holds malformed values ({type(exc).__name__})") from None
        finally:
            fs.release()
        return cls._from_fields(path, {"camera_matrix": K, "T_world_cam": T, "distortion_coefficients": dist,
                                       "image_width": w, "image_height": h, "camera_name": name})

    @classmethod
    def _from_fields(cls, path: Path, f: dict) -> "CameraModel":
        K, T, dist = f.get("camera_matrix"), f.get("T_world_cam"), f.get("distortion_coefficients")
        if K is None or T is None:
            raise CameraModelError(f"calibration file {path} lacks camera_matrix or T_world_cam")
        if K.shape != (3, 3) or T.shape != (4, 4):
            raise CameraModelError(f"calibration file {path}: camera_matrix must be 3x3 and T_world_cam 4x4 "
                                   f"(got {K.shape} and {T.shape})")
        try:
            w, h = int(f.get("image_width", 0)), int(f.get("image_height", 0))
        except (TypeError, ValueError, OverflowError):
            raise CameraModelError(f"calibration file {path} holds malformed values (image size)") from None
        name = f.get("camera_name") or "camera"
        return cls(K=K, T_world_cam=T, width_px=w, height_px=h,
                   dist_coeffs=np.zeros(5) if dist is None else dist, name=str(name), source=str(path))


def _read_filestorage_yaml(path: Path) -> dict:
    """The top-level fields of an OpenCV FileStorage YAML file, matrices (``!!opencv-matrix``) as arrays.

    Raises:
        CameraModelError: the file is not such a file (not text, not YAML, a malformed matrix).
    """
    import yaml

    class _Loader(yaml.SafeLoader):
        pass

    def matrix(loader: yaml.SafeLoader, node: yaml.Node) -> np.ndarray:
        m = loader.construct_mapping(node, deep=True)
        try:
            rows, cols = int(m["rows"]), int(m["cols"])
            return np.asarray(m["data"], dtype=np.float64).reshape(rows, cols)
        except (KeyError, TypeError, ValueError, OverflowError) as exc:
            raise CameraModelError(f"calibration file {path} holds a malformed matrix ({type(exc).__name__})") from None

    _Loader.add_constructor("tag:yaml.org,2002:opencv-matrix", matrix)
    try:
        text = path.read_bytes().decode("utf-8")
        fields = yaml.load(text, Loader=_Loader)  # noqa: S506 (a SafeLoader with one added constructor)
    except (UnicodeDecodeError, yaml.YAMLError, RecursionError, ValueError) as exc:
        first = " ".join(str(exc).split())[:160]
        raise CameraModelError(f"calibration file {path} is not an OpenCV FileStorage file (YAML, XML or JSON as "
                               f"hsim calibrate writes): {first}") from None
    if not isinstance(fields, dict):
        raise CameraModelError(f"calibration file {path} is not an OpenCV FileStorage file (YAML, XML or JSON as "
                               f"hsim calibrate writes): no fields")
    for key in ("camera_matrix", "T_world_cam", "distortion_coefficients"):
        if key in fields and not isinstance(fields[key], np.ndarray):
            raise CameraModelError(f"calibration file {path}: {key} is not an !!opencv-matrix")
    return fields
