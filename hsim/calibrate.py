"""Calibrate a scene's perception camera from rendered images, as one would a real camera.

A checkerboard is mounted on the robot's gripper (added to the scene's MJCF spec
before compiling, see :func:`compile_with_board`). The arm is set to random joint
configurations around one that shows the board to the camera; forward kinematics
(``mj_forward``) gives the gripper pose in the robot base, as a robot's encoders
would. Each configuration is rendered at ``render_scale`` times the task's
resolution (finer corners); views where the board is not found whole, or where
something covers it, are rejected. Then, with :mod:`perception.calibration`:

- intrinsics K and distortion by ``cv2.calibrateCamera`` at the render resolution,
  scaled to the task's resolution;
- the camera in the robot base, ``T_base_cam``, by ``cv2.calibrateHandEye``
  (eye-to-hand) from the per-view board poses (``cv2.solvePnP``) and the gripper
  poses, refined over every corner's reprojection error;
- ``T_world_cam = T_world_base @ T_base_cam``, the base pose from the model.

The result is written as an OpenCV FileStorage YAML file
(:meth:`perception.camera.CameraModel.save`) and compared with the scene's own
(analytic) camera. The board's pose on the gripper is *estimated* (hand-eye), not
read from the model: only joint angles, images and the robot's kinematics are used.
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from controllers import IKConfig, IKSolver, bind
from hsim.errors import CalibrationError, HsimError, InvalidConfig, MalformedScene
from hsim.outputs import check_output_file
from hsim.render import CameraRenderer
from hsim.scene import Scene, load, load_spec
from perception.calibration import (
    DISTORTION_MODELS,
    HAND_EYE_METHODS,
    CalibrationMathError,
    Checkerboard,
    board_pose,
    calibrate_intrinsics,
    camera_deviation,
    detect_corners,
    gripper_board_from_hand_eye,
    homography_residual_px,
    hand_eye_eye_to_hand,
    refine_eye_to_hand,
    scale_intrinsics,
)
from perception.camera import CameraModel, invert_transform

CALIBRATION_SUFFIXES = (".yaml", ".yml", ".xml", ".json")  # what cv2.FileStorage writes

BOARD_BODY = "hsim_calibration_board"
BOARD_MATERIALS = {"white": "hsim_calibration_white", "black": "hsim_calibration_black"}
BOARD_GEOM_GROUP = 1  # visible (group 0, collision, is hidden by the renderer)
BOARD_TABLE_CLEARANCE_M = 0.02  # views that put the board lower than this above the table are rejected
# A board pose only has to be shown roughly where it was sampled: the view is measured, not the target.
BOARD_IK_POS_TOL_M = 0.01
BOARD_IK_ROT_TOL_DEG = 5.0

# The bar for `hsim calibrate` against the scene's own camera.
TOLERANCES = {
    "rms_px": 0.5,
    "focal_err_pct": 1.0,
    "principal_err_px": 2.0,
    "position_err_mm": 5.0,
    "rotation_err_deg": 0.5,
}


@dataclass(frozen=True)
class CalibrationConfig:
    """How the calibration views are made and solved.

    Attributes:
        num_poses: board views to collect (accepted ones), >= 5.
        seed: seed of the random arm configurations.
        render_scale: calibration images are rendered at this multiple of the task's
            camera resolution (finer corners), 1..8.
        board: the checkerboard.
        mount_body: the gripper body the board is fixed to (its frame is the "gripper"
            of the hand-eye calibration); None = the body of the task's grip site.
        board_pos_m: (3,) the board's centre in the mount body's frame, metres.
        board_quat_wxyz: (4,) the board frame's orientation in the mount body's frame.
            The default puts it beside the gripper, face towards the arm's wrist
            (upwards when the gripper points down).
        view_qpos: arm joint angles (radians) the inverse kinematics of each view starts
            from; ``None`` = the task's ``init_qpos``.
        board_width_fraction: (min, max) width of the board in the image as a fraction of
            the image width; sets the range of viewing distances.
        max_tilt_deg: largest tilt of the board away from facing the camera, degrees.
        max_roll_deg: largest rotation of the board about the viewing axis, degrees.
        max_tries_per_pose: give up after ``num_poses * max_tries_per_pose`` rendered
            configurations.
        min_views: fewest usable views to attempt a calibration, 5..num_poses; ``None`` =
            min(8, num_poses).
        max_homography_residual_px: a view is rejected when a detected corner is further
            than this from the best board-to-image homography (a detector slip), pixels of
            the calibration image.
        max_view_rms_factor: after a first calibration, views whose reprojection RMS exceeds
            this multiple of the median view's are dropped and the camera re-estimated.
        min_board_fraction: a view is occluded when less than this fraction of the
            board's image area (inside its outer corners) shows the board body.
        distortion: lens distortion to estimate: "none", "radial" (k1, k2) or "full".
        corner_method: "sb" (findChessboardCornersSB) or "subpix" (findChessboardCorners
            + cornerSubPix).
        hand_eye_method: cv2.calibrateHandEye method ("park", "tsai", "horaud",
            "andreff", "daniilidis").
        refine: refine the hand-eye result over every corner's reprojection error.
    """

    num_poses: int = field(default=25, metadata={"flag": "--poses"})
    seed: int = 0
    render_scale: int = 4
    board: Checkerboard = field(default_factory=Checkerboard)
    mount_body: str | None = None
    board_pos_m: tuple[float, float, float] = (0.0, 0.15, 0.0)
    board_quat_wxyz: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)
    view_qpos: tuple[float, ...] | None = None
    board_width_fraction: tuple[float, float] = (0.4, 0.65)
    max_tilt_deg: float = 35.0
    max_roll_deg: float = 30.0
    max_tries_per_pose: int = 6
    min_views: int | None = None
    max_homography_residual_px: float = 1.0
    max_view_rms_factor: float = 3.0
    min_board_fraction: float = 0.995
    distortion: str = field(default="radial", metadata={"choices": DISTORTION_MODELS})
    corner_method: str = field(default="subpix", metadata={"choices": ("sb", "subpix")})
    hand_eye_method: str = field(default="park", metadata={"choices": tuple(sorted(HAND_EYE_METHODS))})
    refine: bool = True

    def __post_init__(self) -> None:
        if not isinstance(self.num_poses, int) or self.num_poses < 5:
            raise InvalidConfig(f"calibration num_poses must be an integer >= 5, got {self.num_poses!r}")
        if not isinstance(self.render_scale, int) or not 1 <= self.render_scale <= 8:
            raise InvalidConfig(f"calibration render_scale must be an integer in 1..8, got {self.render_scale!r}")
        if not isinstance(self.board, Checkerboard):
            raise InvalidConfig(f"calibration board must be a Checkerboard, got {type(self.board).__name__}")
        if len(self.board_pos_m) != 3 or not all(math.isfinite(v) for v in self.board_pos_m):
            raise InvalidConfig(f"calibration board_pos_m must be 3 finite numbers, got {self.board_pos_m!r}")
        q = np.asarray(self.board_quat_wxyz, dtype=float)
        if q.shape != (4,) or not np.all(np.isfinite(q)) or np.linalg.norm(q) < 1e-9:
            raise InvalidConfig(f"calibration board_quat_wxyz must be a non-zero quaternion (w, x, y, z), got {self.board_quat_wxyz!r}")
        lo, hi = (float(v) for v in self.board_width_fraction)
        if not 0.05 <= lo <= hi <= 0.9:
            raise InvalidConfig(f"calibration board_width_fraction must be (min, max) with 0.05 <= min <= max <= 0.9, got {self.board_width_fraction!r}")
        if not 0.0 <= self.max_tilt_deg <= 60.0:
            raise InvalidConfig(f"calibration max_tilt_deg must be in [0, 60], got {self.max_tilt_deg!r}")
        if not 0.0 <= self.max_roll_deg <= 90.0:
            raise InvalidConfig(f"calibration max_roll_deg must be in [0, 90], got {self.max_roll_deg!r}")
        if not isinstance(self.max_tries_per_pose, int) or self.max_tries_per_pose < 1:
            raise InvalidConfig(f"calibration max_tries_per_pose must be an integer >= 1, got {self.max_tries_per_pose!r}")
        if self.min_views is None:
            object.__setattr__(self, "min_views", min(8, self.num_poses))
        if not isinstance(self.min_views, int) or not 5 <= self.min_views <= self.num_poses:
            raise InvalidConfig(f"calibration min_views must be an integer in 5..num_poses ({self.num_poses}), got {self.min_views!r}")
        if not self.max_homography_residual_px > 0:
            raise InvalidConfig(f"calibration max_homography_residual_px must be > 0, got {self.max_homography_residual_px!r}")
        if not self.max_view_rms_factor > 1:
            raise InvalidConfig(f"calibration max_view_rms_factor must be > 1, got {self.max_view_rms_factor!r}")
        if not 0.0 < self.min_board_fraction <= 1.0:
            raise InvalidConfig(f"calibration min_board_fraction must be in (0, 1], got {self.min_board_fraction!r}")
        if self.distortion not in DISTORTION_MODELS:
            raise InvalidConfig(f"calibration distortion must be one of {DISTORTION_MODELS}, got {self.distortion!r}")
        if self.corner_method not in ("sb", "subpix"):
            raise InvalidConfig(f"calibration corner_method must be 'sb' or 'subpix', got {self.corner_method!r}")
        if self.hand_eye_method not in HAND_EYE_METHODS:
            raise InvalidConfig(f"calibration hand_eye_method must be one of {sorted(HAND_EYE_METHODS)}, got {self.hand_eye_method!r}")


@dataclass(frozen=True)
class CalibrateRequest:
    """Which scene to calibrate and where the calibration goes.

    Attributes:
        scene: scene MJCF file, e.g. scenes/nut_assembly.xml.
        out: calibration file to write (OpenCV FileStorage YAML, or JSON by suffix).
    """

    scene: Path = field(metadata={"positional": True})
    out: Path = Path("runs/calibration.yaml")


# -- the scene with a board ---------------------------------------------------------


def add_board(spec: mujoco.MjSpec, board: Checkerboard, mount_body: str, pos_m: tuple[float, float, float],
              quat_wxyz: tuple[float, float, float, float]) -> None:
    """Add a checkerboard body to an MJCF spec, fixed to ``mount_body``.

    The body ``BOARD_BODY``'s frame is the board frame of :class:`Checkerboard` shifted
    to the squares' centre: the printed face is its z = 0 plane, facing -z. The squares
    are coplanar box tiles (no overlapping faces, so no depth fighting) on a white
    plate behind them; visual only (no contacts), geom group ``BOARD_GEOM_GROUP``.
    """
    parent = spec.body(mount_body)
    if parent is None:
        raise CalibrationError(f"the scene has no body {mount_body!r} to mount the calibration board on; set CalibrationConfig.mount_body")
    spec.add_material(name=BOARD_MATERIALS["white"], rgba=[1, 1, 1, 1], specular=0.0, shininess=0.0, reflectance=0.0)
    spec.add_material(name=BOARD_MATERIALS["black"], rgba=[0, 0, 0, 1], specular=0.0, shininess=0.0, reflectance=0.0)
    body = parent.add_body(name=BOARD_BODY, pos=list(pos_m), quat=list(quat_wxyz))
    c = board.centre_m()
    tile_half_m = 0.00025
    plate_half_m = 0.001
    x0, y0, x1, y1 = board.plate_rect_m()
    common: dict[str, Any] = {"type": mujoco.mjtGeom.mjGEOM_BOX, "contype": 0, "conaffinity": 0, "group": BOARD_GEOM_GROUP,
                              "mass": 1e-3}
    body.add_geom(name=f"{BOARD_BODY}_plate", size=[(x1 - x0) / 2, (y1 - y0) / 2, plate_half_m],
                  pos=[(x0 + x1) / 2 - c[0], (y0 + y1) / 2 - c[1], 2 * tile_half_m + plate_half_m],
                  material=BOARD_MATERIALS["white"], **common)
    nx, ny = board.squares
    for i in range(nx):
        for j in range(ny):
            a0, b0, a1, b1 = board.square_rect_m(i, j)
            body.add_geom(name=f"{BOARD_BODY}_sq{i}_{j}", size=[(a1 - a0) / 2, (b1 - b0) / 2, tile_half_m],
                          pos=[(a0 + a1) / 2 - c[0], (b0 + b1) / 2 - c[1], tile_half_m],
                          material=BOARD_MATERIALS["black" if board.is_black(i, j) else "white"], **common)


def mount_body(scene: Scene, config: CalibrationConfig) -> str:
    """The body the board is fixed to: the configured one, else the body holding the task's grip site."""
    if config.mount_body is not None:
        return config.mount_body
    m = scene.model
    return m.body(int(m.site_bodyid[scene.site_id(scene.task.robot.grip_site)])).name


def compile_with_board(scene: Scene, config: CalibrationConfig) -> mujoco.MjModel:
    """Compile a scene's MJCF as :func:`hsim.scene.load` does, with the board added.

    The spec's mesh and texture folders are robosuite's assets, as in ``hsim.scene``.
    """
    path = Path(scene.path)
    try:
        spec = load_spec(path)
    except MalformedScene as exc:
        raise CalibrationError(str(exc)) from None
    add_board(spec, config.board, mount_body(scene, config), config.board_pos_m, config.board_quat_wxyz)
    try:
        return spec.compile()
    except ValueError as exc:
        raise CalibrationError(f"{path}: cannot compile with the calibration board: {str(exc).strip().splitlines()[0]}") from None


# -- views --------------------------------------------------------------------------


@dataclass(frozen=True)
class BoardView:
    """One accepted calibration view.

    Attributes:
        qpos_arm: (7,) arm joint angles, radians.
        T_base_gripper: (4, 4) mount body in the robot base (forward kinematics), metres.
        corners_uv: (N, 2) detected corners, pixels of the calibration image.
    """

    qpos_arm: np.ndarray
    T_base_gripper: np.ndarray
    corners_uv: np.ndarray


def _body_pose(data: mujoco.MjData, body_id: int) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = data.xmat[body_id].reshape(3, 3)
    T[:3, 3] = data.xpos[body_id]
    return T


def _board_unoccluded_fraction(corners_uv: np.ndarray, board: Checkerboard, seg_body: np.ndarray, board_body_id: int) -> float:
    """Fraction of the pixels inside the outer corners' quadrilateral that show the board."""
    import cv2

    g = corners_uv.reshape(board.inner_rows, board.inner_cols, 2)
    quad = np.array([g[0, 0], g[0, -1], g[-1, -1], g[-1, 0]], dtype=np.float32)
    mask = np.zeros(seg_body.shape, dtype=np.uint8)
    cv2.fillConvexPoly(mask, np.round(quad).astype(np.int32), 1)
    inside = mask.astype(bool)
    if not inside.any():
        return 0.0
    return float(np.mean(seg_body[inside] == board_body_id))


def _subtree_bodies(model: mujoco.MjModel, root_id: int) -> np.ndarray:
    """(nbody,) bool: the bodies at or below ``root_id`` in the kinematic tree."""
    inside = np.zeros(model.nbody, dtype=bool)
    for b in range(model.nbody):
        a = b
        while a > 0 and a != root_id:
            a = model.body_parentid[a]
        inside[b] = a == root_id
    return inside


def _robot_in_contact(model: mujoco.MjModel, data: mujoco.MjData, robot_bodies: np.ndarray, depth_m: float = 1e-4) -> bool:
    """Whether a robot geom penetrates something outside the robot (after ``mj_forward``)."""
    for i in range(data.ncon):
        con = data.contact[i]
        b1, b2 = model.geom_bodyid[con.geom1], model.geom_bodyid[con.geom2]
        if robot_bodies[b1] != robot_bodies[b2] and con.dist < -depth_m:
            return True
    return False


def _board_mask_clear(seg_body: np.ndarray, board_body_id: int, min_pixels: int = 200, min_solidity: float = 0.98) -> bool:
    """A cheap first look at the segmentation: the board is in view and nothing cuts it.

    The board's pixels must be many and fill their own convex hull (a link in front
    of the board leaves a gap in it). Whether its corners are covered is checked after
    detection (:func:`_board_unoccluded_fraction`).
    """
    import cv2

    mask = (seg_body == board_body_id).astype(np.uint8)
    n = int(mask.sum())
    if n < min_pixels:
        return False
    pts = cv2.findNonZero(mask)
    hull_area = cv2.contourArea(cv2.convexHull(pts))
    return hull_area <= 0 or n / (hull_area + 1e-9) >= min_solidity


def _rotation(axis: np.ndarray, angle_rad: float) -> np.ndarray:
    import cv2

    return cv2.Rodrigues((np.asarray(axis, dtype=float) * angle_rad).reshape(3, 1))[0]


def sample_board_target(rng: np.random.Generator, K: np.ndarray, width_px: int, height_px: int,
                        board: Checkerboard, config: CalibrationConfig) -> np.ndarray:
    """A random pose for the board's centre, in the camera frame, that the camera should see.

    The board faces the camera, tilted by up to ``max_tilt_deg`` about a random axis in
    its plane and rolled by up to ``max_roll_deg``; it is ``board_width_fraction`` of
    the image wide and its centre falls where the whole board stays in the image.

    Returns:
        (4, 4) T_cam_boardcentre (OpenCV camera frame; board frame as in :class:`Checkerboard`,
        origin moved to the squares' centre), metres.
    """
    x0, y0, x1, y1 = board.plate_rect_m()
    width_m, height_m = x1 - x0, y1 - y0
    frac = rng.uniform(*config.board_width_fraction)
    depth_m = K[0, 0] * width_m / (frac * width_px)
    # Margins: half the board's (unrotated) extent, with room for the roll.
    half_w = 0.5 * frac * width_px
    half_h = 0.5 * frac * width_px * height_m / width_m
    reach = math.hypot(half_w, half_h) * 1.05
    u = rng.uniform(min(reach, width_px / 2), max(width_px - reach, width_px / 2))
    v = rng.uniform(min(reach, height_px / 2), max(height_px - reach, height_px / 2))
    centre_cam = depth_m * np.linalg.solve(K, np.array([u, v, 1.0]))
    # Facing the camera: board z (into the board) along the viewing ray.
    z = centre_cam / np.linalg.norm(centre_cam)
    x = np.cross(np.array([0.0, 1.0, 0.0]), z)
    x /= np.linalg.norm(x)
    R = np.stack([x, np.cross(z, x), z], axis=1)
    roll = math.radians(rng.uniform(-config.max_roll_deg, config.max_roll_deg))
    tilt_axis_angle = rng.uniform(0.0, 2 * math.pi)
    tilt = math.radians(config.max_tilt_deg) * math.sqrt(rng.uniform(0.0, 1.0))
    tilt_axis = np.array([math.cos(tilt_axis_angle), math.sin(tilt_axis_angle), 0.0])
    R = R @ _rotation(np.array([0.0, 0.0, 1.0]), roll) @ _rotation(tilt_axis, tilt)
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = centre_cam
    return T


def _board_ik(model: mujoco.MjModel, scene: Scene) -> tuple[IKSolver, np.ndarray]:
    """Grip-site IK on the model with the board, and the board's pose in the grip-site frame
    (fixed: the board is mounted on the hand), so a board pose is reached as a grip-site pose."""
    robot = bind(scene.task.robot, model)
    ik = IKSolver(robot, IKConfig(position_tol_m=BOARD_IK_POS_TOL_M, rotation_tol_deg=BOARD_IK_ROT_TOL_DEG))
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    T_world_grip = np.eye(4)
    T_world_grip[:3, :3] = data.site_xmat[robot.grip_site_id].reshape(3, 3)
    T_world_grip[:3, 3] = data.site_xpos[robot.grip_site_id]
    T_grip_board = invert_transform(T_world_grip) @ _body_pose(data, mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY,
                                                                                       BOARD_BODY))
    return ik, T_grip_board


def collect_views(scene: Scene, model: mujoco.MjModel, config: CalibrationConfig, width_px: int, height_px: int,
                  progress: bool = False) -> tuple[list[BoardView], dict[str, int]]:
    """Render the board at random arm configurations; keep the views where it is seen whole.

    Each configuration comes from a random board pose in front of the camera
    (:func:`sample_board_target`), reached by inverse kinematics from ``view_qpos``,
    as an operator would jog the arm to show the board: the scene's nominal camera
    only chooses the poses; what is measured is the joint angles (forward kinematics
    gives ``T_base_gripper``) and the images.

    Returns:
        views: the accepted views (up to ``config.num_poses``).
        rejected: how many configurations were rejected, by reason: ``unreachable`` (the
            arm cannot put the board there), ``not_found`` (the board is not detected
            whole), ``detector_slip`` (a corner off the board's homography),
            ``occluded`` (something covers the board).
    """
    from tqdm import tqdm

    task = scene.task
    name2id = mujoco.mj_name2id
    ik, T_grip_board = _board_ik(model, scene)
    qadr = ik.robot.arm_qpos_adr
    q_view = np.asarray(config.view_qpos if config.view_qpos is not None else task.robot.init_qpos, dtype=float)
    if q_view.shape != qadr.shape:
        raise CalibrationError(f"view_qpos has {q_view.size} values for {qadr.size} arm joints")
    T_board_grip = invert_transform(T_grip_board)
    base_id = name2id(model, mujoco.mjtObj.mjOBJ_BODY, task.robot.base_body)
    mount_id = name2id(model, mujoco.mjtObj.mjOBJ_BODY, mount_body(scene, config))
    board_id = name2id(model, mujoco.mjtObj.mjOBJ_BODY, BOARD_BODY)

    data = mujoco.MjData(model)
    data.qpos[qadr] = q_view
    mujoco.mj_forward(model, data)
    nominal = scene.camera_model(data, width_px=width_px, height_px=height_px)  # only to choose poses

    rng = np.random.default_rng(config.seed)
    views: list[BoardView] = []
    rejected = {"unreachable": 0, "collision": 0, "hidden": 0, "not_found": 0, "detector_slip": 0, "occluded": 0}
    robot_bodies = _subtree_bodies(model, base_id)
    x0, y0, x1, y1 = config.board.plate_rect_m()
    c = config.board.centre_m()
    plate_corners = np.array([[x0, y0, 0], [x1, y0, 0], [x1, y1, 0], [x0, y1, 0]]) - c  # board body frame
    max_tries = config.num_poses * config.max_tries_per_pose
    bar = tqdm(total=config.num_poses, desc="calibration views", unit="view", file=sys.stderr, disable=not progress, leave=False)
    try:
        with CameraRenderer(model, task.camera.name, width_px, height_px) as renderer:
            for _ in range(max_tries):
                if len(views) >= config.num_poses:
                    break
                T_cam_target = sample_board_target(rng, nominal.K, width_px, height_px, config.board, config)
                T_world_grip = nominal.T_world_cam @ T_cam_target @ T_board_grip
                sol = ik.solve(T_world_grip[:3, 3], T_world_grip[:3, :3], q_view, raise_on_failure=False)
                q = sol.q
                reason = None
                if not sol.converged:
                    reason = "unreachable"
                else:
                    data.qpos[qadr] = q
                    mujoco.mj_forward(model, data)
                    T_world_board = _body_pose(data, board_id)
                    board_low_z = float(np.min(plate_corners @ T_world_board[:3, :3].T[:, 2] + T_world_board[2, 3]))
                    seg = None
                    if board_low_z < task.table_top_z_m + BOARD_TABLE_CLEARANCE_M or _robot_in_contact(model, data, robot_bodies):
                        reason = "collision"
                    elif not _board_mask_clear(seg := renderer.segmentation_body(data), board_id):
                        reason = "hidden"
                    elif (corners := detect_corners(renderer.rgb(data), config.board, method=config.corner_method)) is None:
                        reason = "not_found"
                    elif homography_residual_px(corners, config.board) > config.max_homography_residual_px:
                        reason = "detector_slip"
                    elif _board_unoccluded_fraction(corners, config.board, seg, board_id) < config.min_board_fraction:
                        reason = "occluded"
                if reason is not None:
                    rejected[reason] += 1
                    bar.set_postfix(rejected=sum(rejected.values()))
                    continue
                T_base_gripper = invert_transform(_body_pose(data, base_id)) @ _body_pose(data, mount_id)
                views.append(BoardView(qpos_arm=q.copy(), T_base_gripper=T_base_gripper, corners_uv=corners))
                bar.update(1)
    finally:
        bar.close()
    return views, rejected


# -- the calibration --------------------------------------------------------------------


def _reference_camera(scene: Scene) -> tuple[CameraModel, np.ndarray]:
    """The scene's analytic perception camera and the robot base pose T_world_base."""
    data = mujoco.MjData(scene.model)
    data.qpos[scene.arm_qpos_adr] = scene.task.robot.init_qpos
    mujoco.mj_forward(scene.model, data)
    base = scene.body_id(scene.task.robot.base_body)
    return scene.camera_model(data), _body_pose(data, base)


def calibrate_scene(scene_path: str | Path, out_path: str | Path = "runs/calibration.yaml",
                    config: CalibrationConfig | None = None, progress: bool = False) -> dict[str, Any]:
    """Calibrate the perception camera of a scene; write the calibration file.

    Args:
        scene_path: the scene's MJCF (its task file beside it names the camera).
        out_path: calibration file to write (OpenCV FileStorage YAML, or JSON by suffix).
        config: views and solver settings (default :class:`CalibrationConfig`).
        progress: show a progress bar on stderr.
    Returns:
        A report: ``rms_px`` (cv2.calibrateCamera RMS reprojection error, pixels of the
        calibration images), ``focal_err_pct``, ``principal_err_px`` (task resolution),
        ``position_err_mm``, ``rotation_err_deg`` (against the scene's camera),
        ``projection_rms_px`` (RMS pixel distance between the two cameras' projections,
        task resolution), ``hand_eye_rms_px``, ``num_views_used``, ``num_views_rejected``,
        ``out_path``, ``camera``, ``image_size``, ``calibration_image_size``, ``K``,
        ``dist_coeffs``, ``T_world_cam``, ``T_gripper_board``, ``tolerances``, ``within_tolerances``.
    Raises:
        CalibrationError: the scene cannot be loaded, or too few views show the board,
            or OpenCV cannot estimate the camera.
    """
    config = config or CalibrationConfig()
    check_output_file(out_path, CALIBRATION_SUFFIXES, what="calibration file")  # before any work
    try:
        scene = load(scene_path)
    except CalibrationError:
        raise
    except HsimError as exc:
        raise CalibrationError(f"cannot calibrate: {exc}") from None
    model = compile_with_board(scene, config)
    w, h = scene.task.camera.width, scene.task.camera.height
    s = config.render_scale
    W, H = w * s, h * s
    views, rejected = collect_views(scene, model, config, W, H, progress=progress)
    rejected["poor_fit"] = 0
    if len(views) < config.min_views:
        raise CalibrationError(
            f"only {len(views)} of {len(views) + sum(rejected.values())} board views were usable (need {config.min_views}); "
            f"the board is not seen whole by camera {scene.task.camera.name!r}: adjust view_qpos, board_width_fraction or board_pos_m"
        )
    obj = config.board.object_points()
    image_points = [v.corners_uv for v in views]
    try:
        K_cal, dist, rms_px = calibrate_intrinsics(image_points, obj, (W, H), distortion=config.distortion)
        poses = [board_pose(p, obj, K_cal, dist) for p in image_points]
        view_rms = np.array([r for _T, r in poses])
        keep = view_rms <= config.max_view_rms_factor * float(np.median(view_rms))
        if not keep.all():  # drop views that fit much worse than the rest, re-estimate
            views = [v for v, k in zip(views, keep) if k]
            rejected["poor_fit"] = int((~keep).sum())
            if len(views) < config.min_views:
                raise CalibrationError(f"only {len(views)} board views fit the camera model (need {config.min_views})")
            image_points = [v.corners_uv for v in views]
            K_cal, dist, rms_px = calibrate_intrinsics(image_points, obj, (W, H), distortion=config.distortion)
            poses = [board_pose(p, obj, K_cal, dist) for p in image_points]
        T_cam_board = [T for T, _r in poses]
        T_base_gripper = [v.T_base_gripper for v in views]
        T_base_cam = hand_eye_eye_to_hand(T_base_gripper, T_cam_board, method=config.hand_eye_method)
        T_gripper_board = gripper_board_from_hand_eye(T_base_gripper, T_cam_board, T_base_cam)
        # iterations=0 only measures the closed-form solution's reprojection error.
        T_base_cam, T_gripper_board, hand_eye_rms_px = refine_eye_to_hand(
            T_base_gripper, image_points, obj, K_cal, dist, T_base_cam, T_gripper_board,
            iterations=20 if config.refine else 0)
    except CalibrationMathError as exc:
        raise CalibrationError(f"calibration of camera {scene.task.camera.name!r} failed: {exc}") from None

    reference, T_world_base = _reference_camera(scene)
    measured = CameraModel(
        K=scale_intrinsics(K_cal, 1.0 / s), T_world_cam=T_world_base @ T_base_cam, width_px=w, height_px=h,
        dist_coeffs=dist, name=scene.task.camera.name, source=str(out_path),
    )
    dev = camera_deviation(measured, reference)
    figures = {
        "rms_px": rms_px,
        "focal_err_pct": dev["focal_err_pct"],
        "principal_err_px": dev["principal_err_px"],
        "position_err_mm": dev["position_err_mm"],
        "rotation_err_deg": dev["rotation_err_deg"],
    }
    extra = {**figures, "projection_rms_px": dev["rms_px"], "hand_eye_rms_px": hand_eye_rms_px,
             "num_views_used": float(len(views)), "calibration_scale": float(s)}
    written = measured.save(out_path, extra=extra)
    return {
        "scene": str(scene.path),
        "camera": scene.task.camera.name,
        "out_path": str(written),
        **figures,
        "projection_rms_px": dev["rms_px"],
        "hand_eye_rms_px": hand_eye_rms_px,
        "hand_eye_method": config.hand_eye_method + (" + reprojection refinement" if config.refine else ""),
        "num_views_used": len(views),
        "num_views_rejected": sum(rejected.values()),
        "rejected_by_reason": rejected,
        "image_size": [w, h],
        "calibration_image_size": [W, H],
        "K": measured.K.tolist(),
        "dist_coeffs": measured.dist_coeffs.tolist(),
        "T_world_cam": measured.T_world_cam.tolist(),
        "T_gripper_board": T_gripper_board.tolist(),
        "tolerances": dict(TOLERANCES),
        "within_tolerances": all(figures[k] < tol for k, tol in TOLERANCES.items()),
    }


def format_report(report: dict[str, Any]) -> str:
    """The report as a few lines of text for a terminal."""
    tol = report.get("tolerances", TOLERANCES)

    def mark(key: str) -> str:
        return "ok" if report[key] < tol[key] else f"OVER {tol[key]}"

    w, h = report["image_size"]
    W, H = report["calibration_image_size"]
    K = np.asarray(report["K"])
    lines = [
        f"calibrated camera {report['camera']!r} from {report['num_views_used']} board views "
        f"({report['num_views_rejected']} rejected), images {W}x{H}, calibration for {w}x{h}",
        f"  K: fx {K[0, 0]:.3f}  fy {K[1, 1]:.3f}  cx {K[0, 2]:.3f}  cy {K[1, 2]:.3f}",
        f"  RMS reprojection error   {report['rms_px']:.4f} px ({W}x{H})   [{mark('rms_px')}]",
        "  deviation from the scene's camera:",
        f"    focal length           {report['focal_err_pct']:.4f} %   [{mark('focal_err_pct')}]",
        f"    principal point        {report['principal_err_px']:.4f} px  [{mark('principal_err_px')}]",
        f"    position               {report['position_err_mm']:.3f} mm  [{mark('position_err_mm')}]",
        f"    rotation               {report['rotation_err_deg']:.4f} deg [{mark('rotation_err_deg')}]",
        f"    projection (RMS)       {report['projection_rms_px']:.4f} px",
        f"  written to {report['out_path']}",
    ]
    return "\n".join(lines)
