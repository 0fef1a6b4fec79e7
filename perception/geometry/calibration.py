"""Camera calibration maths with OpenCV: board, corners, intrinsics, board poses, hand-eye.

Pure functions (numpy and OpenCV in, numpy out); nothing here knows a simulator.
The flow a calibration follows, as with a real camera and robot:

1. a :class:`Checkerboard` held by the robot is imaged at many poses;
2. :func:`detect_corners` finds its inner corners with sub-pixel accuracy;
3. :func:`calibrate_intrinsics` (``cv2.calibrateCamera``) gives K and distortion;
4. :func:`board_pose` (``cv2.solvePnP``) gives the board in the camera, ``T_cam_board``;
5. :func:`hand_eye_eye_to_hand` (``cv2.calibrateHandEye``) gives the static camera
   in the robot base, ``T_base_cam``, from those and the robot's ``T_base_gripper``;
   :func:`refine_eye_to_hand` polishes it (and the board's mount on the gripper) by
   minimising the reprojection error of every corner in every view;
6. :func:`camera_deviation` compares a measured camera with a reference one.

Frames and conventions are OpenCV's (see :mod:`perception.geometry.camera`): camera x right,
y down, z forward; pixel centres at integers; ``T_a_b`` maps points in frame b to
frame a. The board frame ``board`` has its origin at the first inner corner, x along
a row of corners, y along a column, z into the board (away from its printed face),
so that a camera facing the board sees x to the right and y down.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from perception.geometry.camera import CameraModel, invert_transform, rotation_angle_deg


class CalibrationMathError(ValueError):
    """Calibration inputs are invalid or OpenCV could not estimate a result."""


# -- the board ---------------------------------------------------------------


@dataclass(frozen=True)
class Checkerboard:
    """A checkerboard calibration target.

    Attributes:
        inner_cols: inner corners along the board's x axis (a row of corners); >= 3.
        inner_rows: inner corners along the board's y axis; >= 3. ``inner_cols`` and
            ``inner_rows`` must differ in parity, so the board is not symmetric under a
            half turn and its corners have one order (see :func:`detect_corners`).
        square_m: side of one square, metres.
        margin_m: white border around the squares, metres (detectors want about one
            square of it).

    Square (i, j), i = 0..inner_cols along x and j = 0..inner_rows along y, covers
    x in [(i-1) s, i s], y in [(j-1) s, j s] and is black when i + j is even, so the
    square outside the first corner (0, 0) is black and the one outside the last is
    white.
    """

    inner_cols: int = 9
    inner_rows: int = 6
    square_m: float = 0.02
    margin_m: float = 0.02

    def __post_init__(self) -> None:
        if self.inner_cols < 3 or self.inner_rows < 3:
            raise CalibrationMathError(f"checkerboard needs >= 3 inner corners each way, got {self.inner_cols}x{self.inner_rows}")
        if (self.inner_cols - self.inner_rows) % 2 == 0:
            raise CalibrationMathError(
                f"checkerboard inner corners {self.inner_cols}x{self.inner_rows} must differ in parity "
                "(e.g. 9x6), or its corner order is ambiguous under a half turn"
            )
        if not (math.isfinite(self.square_m) and self.square_m > 0):
            raise CalibrationMathError(f"checkerboard square_m must be positive, got {self.square_m}")
        if not (math.isfinite(self.margin_m) and self.margin_m >= 0):
            raise CalibrationMathError(f"checkerboard margin_m must be >= 0, got {self.margin_m}")

    @property
    def pattern_size(self) -> tuple[int, int]:
        """(columns, rows) of inner corners, as OpenCV's detectors take it."""
        return (self.inner_cols, self.inner_rows)

    @property
    def num_corners(self) -> int:
        return self.inner_cols * self.inner_rows

    @property
    def squares(self) -> tuple[int, int]:
        """(squares along x, squares along y)."""
        return (self.inner_cols + 1, self.inner_rows + 1)

    def object_points(self) -> np.ndarray:
        """(N, 3) float64 inner corners in the board frame, metres, z = 0.

        Row by row (y), left to right (x) in each row: OpenCV's detector order.
        """
        c, r = np.meshgrid(np.arange(self.inner_cols), np.arange(self.inner_rows))
        pts = np.stack([c.ravel(), r.ravel(), np.zeros(c.size)], axis=1) * self.square_m
        return pts.astype(np.float64)

    def square_rect_m(self, i: int, j: int) -> tuple[float, float, float, float]:
        """(x_min, y_min, x_max, y_max) of square (i, j) in the board frame, metres."""
        s = self.square_m
        return ((i - 1) * s, (j - 1) * s, i * s, j * s)

    def is_black(self, i: int, j: int) -> bool:
        return (i + j) % 2 == 0

    def plate_rect_m(self) -> tuple[float, float, float, float]:
        """(x_min, y_min, x_max, y_max) of the whole board, border included, metres."""
        s, m = self.square_m, self.margin_m
        return (-s - m, -s - m, self.inner_cols * s + m, self.inner_rows * s + m)

    def centre_m(self) -> np.ndarray:
        """(3,) centre of the squares in the board frame, metres."""
        return np.array([(self.inner_cols - 1) * self.square_m / 2, (self.inner_rows - 1) * self.square_m / 2, 0.0])


# -- corners -----------------------------------------------------------------


def _to_gray(image: np.ndarray) -> np.ndarray:
    img = np.asarray(image)
    if img.ndim == 3:
        img = cv2.cvtColor(np.ascontiguousarray(img), cv2.COLOR_RGB2GRAY)
    if img.dtype != np.uint8:
        raise CalibrationMathError(f"images must be uint8, got {img.dtype}")
    return np.ascontiguousarray(img)


def _order_corners(gray: np.ndarray, corners_uv: np.ndarray, board: Checkerboard) -> np.ndarray | None:
    """Reorder detected corners to the board's own order (see :class:`Checkerboard`).

    OpenCV's detectors return a grid whose start corner is not fixed. Of the four
    orders of the grid (flips of rows and columns), keep the ones that are not
    mirror images (the board is seen from its front, so board x -> image right,
    y -> down turns clockwise on screen), then the one whose square outside corner
    (0, 0) is darker than the square outside the last corner.
    """
    grid = corners_uv.reshape(board.inner_rows, board.inner_cols, 2)
    obj = board.object_points()[:, :2]
    s = board.square_m
    probe_first = np.array([[-s / 2, -s / 2]])
    probe_last = np.array([[(board.inner_cols - 0.5) * s, (board.inner_rows - 0.5) * s]])
    best: tuple[float, np.ndarray] | None = None
    for flip_r in (False, True):
        for flip_c in (False, True):
            g = grid[::-1] if flip_r else grid
            g = g[:, ::-1] if flip_c else g
            ex = g[0, 1] - g[0, 0]
            ey = g[1, 0] - g[0, 0]
            if ex[0] * ey[1] - ex[1] * ey[0] <= 0:  # mirror image: the board's back
                continue
            uv = g.reshape(-1, 2)
            H, _ = cv2.findHomography(obj, uv)
            if H is None:
                continue
            probes = cv2.perspectiveTransform(np.concatenate([probe_first, probe_last])[None], H)[0]
            vals = []
            for u, v in probes:
                ui, vi = int(round(u)), int(round(v))
                if not (0 <= ui < gray.shape[1] and 0 <= vi < gray.shape[0]):
                    vals.append(np.nan)
                    continue
                vals.append(float(gray[max(vi - 1, 0):vi + 2, max(ui - 1, 0):ui + 2].mean()))
            if not np.all(np.isfinite(vals)):
                continue
            contrast = vals[1] - vals[0]  # white minus black: positive for the right order
            if best is None or contrast > best[0]:
                best = (contrast, uv)
    if best is None or best[0] <= 0:
        return None
    return best[1].astype(np.float64)


def detect_corners(image: np.ndarray, board: Checkerboard, method: str = "sb") -> np.ndarray | None:
    """Inner corners of ``board`` in an image, sub-pixel, in the board's order.

    Args:
        image: (H, W, 3) RGB or (H, W) grey, uint8.
        board: the checkerboard.
        method: ``"sb"`` (``cv2.findChessboardCornersSB`` with ``CALIB_CB_ACCURACY``,
            sub-pixel by construction) or ``"subpix"`` (``cv2.findChessboardCorners``
            then ``cv2.cornerSubPix``).
    Returns:
        (N, 2) float64 pixel coordinates (OpenCV: pixel centres at integers), N =
        ``board.num_corners``, ordered as :meth:`Checkerboard.object_points`; ``None``
        when the whole board is not found.
    """
    gray = _to_gray(image)
    if method == "sb":
        flags = cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_EXHAUSTIVE | cv2.CALIB_CB_ACCURACY
        found, corners = cv2.findChessboardCornersSB(gray, board.pattern_size, flags=flags)
    elif method == "subpix":
        flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
        found, corners = cv2.findChessboardCorners(gray, board.pattern_size, flags=flags)
        if found:
            # Search window: a third of the smallest square side seen, at least 2 px.
            c = corners.reshape(board.inner_rows, board.inner_cols, 2)
            side = min(np.linalg.norm(np.diff(c, axis=0), axis=2).min(), np.linalg.norm(np.diff(c, axis=1), axis=2).min())
            win = max(2, int(side / 3))
            criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 100, 1e-4)
            corners = cv2.cornerSubPix(gray, corners, (win, win), (-1, -1), criteria)
    else:
        raise CalibrationMathError(f"corner method must be 'sb' or 'subpix', got {method!r}")
    if not found or corners is None or len(corners) != board.num_corners:
        return None
    return _order_corners(gray, np.asarray(corners, dtype=np.float64).reshape(-1, 2), board)


def homography_residual_px(corners_uv: np.ndarray, board: Checkerboard) -> float:
    """Largest distance, pixels, of a detected corner from the best board-to-image homography.

    A planar board seen by a pinhole camera maps to the image by a homography, so on an
    undistorted image a corner far from it was mislocated (a detector slip). Lens
    distortion adds its own, smooth residual; compare with a threshold that allows it.

    Args:
        corners_uv: (N, 2) corners in the board's order.
    """
    obj = board.object_points()[:, :2]
    uv = np.asarray(corners_uv, dtype=np.float64).reshape(-1, 2)
    H, _ = cv2.findHomography(obj, uv, 0)
    if H is None:
        return math.inf
    proj = cv2.perspectiveTransform(obj[None], H)[0]
    return float(np.linalg.norm(proj - uv, axis=1).max())


# -- intrinsics ----------------------------------------------------------------

DISTORTION_MODELS = ("none", "radial", "full")


def calibrate_intrinsics(
    image_points: Sequence[np.ndarray],
    object_points: Sequence[np.ndarray] | np.ndarray,
    image_size: tuple[int, int],
    distortion: str = "radial",
) -> tuple[np.ndarray, np.ndarray, float]:
    """Intrinsics from many views of a planar board (``cv2.calibrateCamera``).

    Args:
        image_points: per view, (N_i, 2) pixel coordinates of the board's corners.
        object_points: per view (N_i, 3) board-frame corners in metres, or one (N, 3)
            array used for every view.
        image_size: (width_px, height_px) of the images.
        distortion: which lens distortion to estimate: ``"none"`` (ideal pinhole),
            ``"radial"`` (k1, k2), ``"full"`` (k1, k2, p1, p2, k3).
    Returns:
        K: (3, 3) float64 intrinsics, pixels.
        dist_coeffs: (5,) float64 (k1, k2, p1, p2, k3).
        rms_px: RMS reprojection error over all corners, pixels.
    """
    if len(image_points) < 3:
        raise CalibrationMathError(f"calibrate_intrinsics needs >= 3 views, got {len(image_points)}")
    if distortion not in DISTORTION_MODELS:
        raise CalibrationMathError(f"distortion must be one of {DISTORTION_MODELS}, got {distortion!r}")
    if isinstance(object_points, np.ndarray) and object_points.ndim == 2:
        object_points = [object_points] * len(image_points)
    if len(object_points) != len(image_points):
        raise CalibrationMathError(f"{len(object_points)} object point sets for {len(image_points)} views")
    obj = [np.asarray(o, dtype=np.float32).reshape(-1, 1, 3) for o in object_points]
    img = [np.asarray(p, dtype=np.float32).reshape(-1, 1, 2) for p in image_points]
    for i, (o, p) in enumerate(zip(obj, img)):
        if len(o) != len(p) or len(o) < 4:
            raise CalibrationMathError(f"view {i}: {len(o)} object points for {len(p)} image points (need >= 4, equal)")
    w, h = int(image_size[0]), int(image_size[1])
    flags = 0
    if distortion in ("none", "radial"):
        flags |= cv2.CALIB_ZERO_TANGENT_DIST | cv2.CALIB_FIX_K3
    if distortion == "none":
        flags |= cv2.CALIB_FIX_K1 | cv2.CALIB_FIX_K2
    criteria = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 200, 1e-12)
    try:
        rms, K, dist, _rvecs, _tvecs = cv2.calibrateCamera(obj, img, (w, h), None, None, flags=flags, criteria=criteria)
    except cv2.error as exc:
        raise CalibrationMathError(f"cv2.calibrateCamera failed: {exc.msg.strip()}") from None
    dist5 = np.zeros(5)
    d = np.asarray(dist, dtype=np.float64).ravel()[:5]
    dist5[: len(d)] = d
    return np.asarray(K, dtype=np.float64), dist5, float(rms)


def scale_intrinsics(K: np.ndarray, scale_x: float, scale_y: float | None = None) -> np.ndarray:
    """K for the same camera at another resolution (w' = w * scale_x, h' = h * scale_y).

    With pixel centres at integers, pixel edges are at -0.5, so a point at u maps to
    (u + 0.5) * s - 0.5: fx' = fx * s, cx' = (cx + 0.5) * s - 0.5 (likewise y).
    """
    sy = scale_x if scale_y is None else scale_y
    K = np.asarray(K, dtype=np.float64)
    out = K.copy()
    out[0, 0] = K[0, 0] * scale_x
    out[0, 1] = K[0, 1] * scale_x
    out[0, 2] = (K[0, 2] + 0.5) * scale_x - 0.5
    out[1, 1] = K[1, 1] * sy
    out[1, 2] = (K[1, 2] + 0.5) * sy - 0.5
    return out


# -- poses -----------------------------------------------------------------------


def transform_from_rvec_tvec(rvec: np.ndarray, tvec: np.ndarray) -> np.ndarray:
    """(4, 4) transform from an OpenCV rotation vector (3,) and translation (3,)."""
    T = np.eye(4)
    T[:3, :3] = cv2.Rodrigues(np.asarray(rvec, dtype=np.float64).reshape(3, 1))[0]
    T[:3, 3] = np.asarray(tvec, dtype=np.float64).ravel()
    return T


def rvec_tvec_from_transform(T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """OpenCV rotation vector (3,) and translation (3,) of a (4, 4) transform."""
    rvec = cv2.Rodrigues(np.asarray(T[:3, :3], dtype=np.float64))[0].ravel()
    return rvec, np.asarray(T[:3, 3], dtype=np.float64).copy()


def board_pose(
    image_points: np.ndarray, object_points: np.ndarray, K: np.ndarray, dist_coeffs: np.ndarray | None = None
) -> tuple[np.ndarray, float]:
    """Pose of the board in the camera from one view (``cv2.solvePnP``, then LM refinement).

    Args:
        image_points: (N, 2) corner pixels.
        object_points: (N, 3) the same corners in the board frame, metres.
        K: (3, 3) intrinsics; dist_coeffs: (5,) distortion or None.
    Returns:
        T_cam_board: (4, 4) board frame in the camera frame, metres.
        rms_px: RMS reprojection error of this view, pixels.
    """
    obj = np.asarray(object_points, dtype=np.float64).reshape(-1, 3)
    img = np.asarray(image_points, dtype=np.float64).reshape(-1, 2)
    dist = np.zeros(5) if dist_coeffs is None else np.asarray(dist_coeffs, dtype=np.float64).ravel()
    ok, rvec, tvec = cv2.solvePnP(obj, img, K, dist, flags=cv2.SOLVEPNP_IPPE)
    if not ok:
        ok, rvec, tvec = cv2.solvePnP(obj, img, K, dist, flags=cv2.SOLVEPNP_ITERATIVE)
    if not ok:
        raise CalibrationMathError("cv2.solvePnP found no board pose")
    rvec, tvec = cv2.solvePnPRefineLM(obj, img, K, dist, rvec, tvec)
    proj, _ = cv2.projectPoints(obj, rvec, tvec, K, dist)
    rms = float(np.sqrt(np.mean(np.sum((proj.reshape(-1, 2) - img) ** 2, axis=1))))
    return transform_from_rvec_tvec(rvec, tvec), rms


# -- hand-eye --------------------------------------------------------------------

HAND_EYE_METHODS = {
    "tsai": cv2.CALIB_HAND_EYE_TSAI,
    "park": cv2.CALIB_HAND_EYE_PARK,
    "horaud": cv2.CALIB_HAND_EYE_HORAUD,
    "andreff": cv2.CALIB_HAND_EYE_ANDREFF,
    "daniilidis": cv2.CALIB_HAND_EYE_DANIILIDIS,
}


def hand_eye_eye_to_hand(
    T_base_gripper: Sequence[np.ndarray], T_cam_board: Sequence[np.ndarray], method: str = "park"
) -> np.ndarray:
    """A static camera's pose in the robot base from board views (``cv2.calibrateHandEye``).

    Eye-to-hand: the board is fixed to the gripper, the camera to the world. OpenCV's
    function solves the eye-in-hand AX = XB; fed the *inverted* gripper poses
    (base in gripper, in the slots named ``gripper2base``) it returns the camera in
    the base instead of the camera in the gripper.

    Args:
        T_base_gripper: per view, (4, 4) gripper pose in the robot base (forward
            kinematics), metres.
        T_cam_board: per view, (4, 4) board pose in the camera (:func:`board_pose`).
        method: one of :data:`HAND_EYE_METHODS`.
    Returns:
        T_base_cam: (4, 4) camera frame (OpenCV convention) in the robot base frame.
    """
    if method not in HAND_EYE_METHODS:
        raise CalibrationMathError(f"hand-eye method must be one of {sorted(HAND_EYE_METHODS)}, got {method!r}")
    if len(T_base_gripper) != len(T_cam_board):
        raise CalibrationMathError(f"{len(T_base_gripper)} gripper poses for {len(T_cam_board)} board poses")
    if len(T_base_gripper) < 3:
        raise CalibrationMathError(f"hand-eye calibration needs >= 3 poses, got {len(T_base_gripper)}")
    T_gripper_base = [invert_transform(np.asarray(T, dtype=np.float64)) for T in T_base_gripper]
    R_g, t_g = [T[:3, :3] for T in T_gripper_base], [T[:3, 3].reshape(3, 1) for T in T_gripper_base]
    R_c = [np.asarray(T, dtype=np.float64)[:3, :3] for T in T_cam_board]
    t_c = [np.asarray(T, dtype=np.float64)[:3, 3].reshape(3, 1) for T in T_cam_board]
    try:
        R, t = cv2.calibrateHandEye(R_g, t_g, R_c, t_c, method=HAND_EYE_METHODS[method])
    except cv2.error as exc:
        raise CalibrationMathError(f"cv2.calibrateHandEye failed: {exc.msg.strip()}") from None
    T_base_cam = np.eye(4)
    T_base_cam[:3, :3] = _nearest_rotation(np.asarray(R, dtype=np.float64))
    T_base_cam[:3, 3] = np.asarray(t, dtype=np.float64).ravel()
    if not np.all(np.isfinite(T_base_cam)):
        raise CalibrationMathError("cv2.calibrateHandEye returned a non-finite pose (poses too alike?)")
    return T_base_cam


def gripper_board_from_hand_eye(
    T_base_gripper: Sequence[np.ndarray], T_cam_board: Sequence[np.ndarray], T_base_cam: np.ndarray
) -> np.ndarray:
    """The board's mount on the gripper, ``T_gripper_board`` (4, 4), averaged over views.

    Per view T_gripper_board = T_base_gripper^-1 T_base_cam T_cam_board; rotations are
    averaged by projecting their mean onto SO(3).
    """
    Ts = [invert_transform(np.asarray(Tg)) @ T_base_cam @ np.asarray(Tc) for Tg, Tc in zip(T_base_gripper, T_cam_board)]
    out = np.eye(4)
    out[:3, :3] = _nearest_rotation(np.mean([T[:3, :3] for T in Ts], axis=0))
    out[:3, 3] = np.mean([T[:3, 3] for T in Ts], axis=0)
    return out


def _nearest_rotation(M: np.ndarray) -> np.ndarray:
    U, _, Vt = np.linalg.svd(M)
    R = U @ Vt
    if np.linalg.det(R) < 0:
        U[:, -1] *= -1
        R = U @ Vt
    return R


def _pose_from_params(x: np.ndarray) -> np.ndarray:
    return transform_from_rvec_tvec(x[:3], x[3:6])


def refine_eye_to_hand(
    T_base_gripper: Sequence[np.ndarray],
    image_points: Sequence[np.ndarray],
    object_points: np.ndarray,
    K: np.ndarray,
    dist_coeffs: np.ndarray | None,
    T_base_cam: np.ndarray,
    T_gripper_board: np.ndarray,
    iterations: int = 20,
) -> tuple[np.ndarray, np.ndarray, float]:
    """Joint least-squares refinement of the eye-to-hand chain over every corner.

    Minimises sum over views i and corners j of
    |project(K, T_base_cam^-1 T_base_gripper_i T_gripper_board X_j) - x_ij|^2 over the
    12 pose parameters of ``T_base_cam`` and ``T_gripper_board`` (Gauss-Newton with a
    Levenberg damping, numeric Jacobian). The closed-form hand-eye solution fits pose
    pairs; this fits the pixels, which is what the camera measured.

    Args:
        T_base_gripper: per view (4, 4) gripper poses in the base, metres.
        image_points: per view (N, 2) corner pixels.
        object_points: (N, 3) board-frame corners, metres.
        K, dist_coeffs: the camera's intrinsics (held fixed).
        T_base_cam, T_gripper_board: (4, 4) initial guesses.
    Returns:
        T_base_cam, T_gripper_board: refined (4, 4) poses.
        rms_px: final RMS reprojection error over all corners, pixels.
    """
    obj = np.asarray(object_points, dtype=np.float64).reshape(-1, 3)
    dist = np.zeros(5) if dist_coeffs is None else np.asarray(dist_coeffs, dtype=np.float64).ravel()
    img = np.concatenate([np.asarray(p, dtype=np.float64).reshape(-1, 2) for p in image_points])
    Tg = [np.asarray(T, dtype=np.float64) for T in T_base_gripper]

    def residuals(x: np.ndarray) -> np.ndarray:
        T_cam_base = invert_transform(_pose_from_params(x[:6]))
        T_gb = _pose_from_params(x[6:])
        out = []
        for T in Tg:
            rvec, tvec = rvec_tvec_from_transform(T_cam_base @ T @ T_gb)
            proj, _ = cv2.projectPoints(obj, rvec, tvec, K, dist)
            out.append(proj.reshape(-1, 2))
        return (np.concatenate(out) - img).ravel()

    x = np.concatenate([*rvec_tvec_from_transform(T_base_cam), *rvec_tvec_from_transform(T_gripper_board)])
    r = residuals(x)
    cost = float(r @ r)
    lam = 1e-3
    steps = np.array([1e-6] * 3 + [1e-6] * 3 + [1e-6] * 3 + [1e-6] * 3)
    for _ in range(iterations):
        J = np.empty((r.size, x.size))
        for k in range(x.size):
            dx = np.zeros_like(x)
            dx[k] = steps[k]
            J[:, k] = (residuals(x + dx) - residuals(x - dx)) / (2 * steps[k])
        A = J.T @ J
        g = J.T @ r
        improved = False
        for _ in range(10):
            delta = -np.linalg.solve(A + lam * np.diag(np.diag(A) + 1e-12), g)
            r_new = residuals(x + delta)
            cost_new = float(r_new @ r_new)
            if cost_new < cost:
                x, r, cost = x + delta, r_new, cost_new
                lam = max(lam / 10, 1e-9)
                improved = True
                break
            lam *= 10
        if not improved or np.linalg.norm(delta) < 1e-12:
            break
    rms = math.sqrt(cost / (r.size / 2))
    return _pose_from_params(x[:6]), _pose_from_params(x[6:]), rms


# -- comparison --------------------------------------------------------------------


def camera_deviation(measured: CameraModel, reference: CameraModel, depth_m: float = 1.0, grid: int = 11) -> dict[str, float]:
    """How far a measured camera is from a reference one.

    Both must have the same resolution (scale one first, :func:`scale_intrinsics`).

    Args:
        measured, reference: the cameras.
        depth_m: depth (in the reference camera) of the test points for ``rms_px``.
        grid: test points per image side for ``rms_px``.
    Returns:
        rms_px: RMS distance, pixels, between where the two cameras project a
            ``grid`` x ``grid`` set of world points that the reference camera sees at
            its pixel grid at ``depth_m`` (pinhole projection, as downstream uses it);
        focal_err_pct: largest relative error of fx, fy, percent;
        principal_err_px: distance between the principal points, pixels;
        position_err_mm: distance between the camera centres, millimetres;
        rotation_err_deg: angle of the relative rotation, degrees.
    """
    if (measured.width_px, measured.height_px) != (reference.width_px, reference.height_px):
        raise CalibrationMathError(
            f"cameras differ in resolution: {measured.width_px}x{measured.height_px} vs "
            f"{reference.width_px}x{reference.height_px}; scale the intrinsics first"
        )
    Km, Kr = measured.K, reference.K
    focal = max(abs(Km[0, 0] - Kr[0, 0]) / Kr[0, 0], abs(Km[1, 1] - Kr[1, 1]) / Kr[1, 1]) * 100.0
    principal = float(np.hypot(Km[0, 2] - Kr[0, 2], Km[1, 2] - Kr[1, 2]))
    position = float(np.linalg.norm(measured.T_world_cam[:3, 3] - reference.T_world_cam[:3, 3])) * 1000.0
    rotation = rotation_angle_deg(measured.T_world_cam[:3, :3], reference.T_world_cam[:3, :3])
    u = np.linspace(0, reference.width_px - 1, grid)
    v = np.linspace(0, reference.height_px - 1, grid)
    uu, vv = np.meshgrid(u, v)
    uv_ref = np.stack([uu.ravel(), vv.ravel()], axis=1)
    points_world = reference.back_project(uv_ref, np.full(len(uv_ref), depth_m))
    uv_meas, _ = measured.project(points_world)
    rms = float(np.sqrt(np.nanmean(np.sum((uv_meas - uv_ref) ** 2, axis=1))))
    return {
        "rms_px": rms,
        "focal_err_pct": float(focal),
        "principal_err_px": principal,
        "position_err_mm": position,
        "rotation_err_deg": float(rotation),
    }
