"""The calibration views of ``hsim calibrate``: the board on the gripper shown to the camera at random arm
configurations, and the views kept.

:func:`collect_views` samples a board pose the camera should see (:func:`sample_board_target`), reaches it
by inverse kinematics, renders the configuration and keeps it when :class:`ViewScreen` finds the board
whole and uncovered; each kept :class:`BoardView` holds the joint angles, the gripper pose from forward
kinematics and the detected corners.
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass

import mujoco
import numpy as np

from controllers import IKConfig, IKSolver, bind
from hsim.tools.calibration_board import BOARD_BODY, mount_body
from hsim.tools.calibration_config import CalibrationConfig
from hsim.errors import CalibrationError
from hsim.world.render import CameraRenderer
from hsim.scene import Scene
from perception.geometry.calibration import Checkerboard, detect_corners, homography_residual_px
from perception.geometry.camera import invert_transform

BOARD_TABLE_CLEARANCE_M = 0.02  # views that put the board lower than this above the table are rejected
# A board pose only has to be shown roughly where it was sampled: the view is measured, not the target.
BOARD_IK_POS_TOL_M = 0.01
BOARD_IK_ROT_TOL_DEG = 5.0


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


def T_world_body(data: mujoco.MjData, body_id: int) -> np.ndarray:
    """(4, 4) pose of body ``body_id`` in the world, metres, as the last ``mj_forward`` / ``mj_kinematics`` left it."""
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
    board_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, BOARD_BODY)
    T_grip_board = invert_transform(T_world_grip) @ T_world_body(data, board_id)
    return ik, T_grip_board


class ViewScreen:
    """The tests a rendered arm configuration passes to be a calibration view, cheapest first.

    Build one per model with the board (:func:`hsim.tools.calibration_board.compile_with_board`); call
    :meth:`rejection` after ``mj_forward`` at each configuration.

    Args:
        model: the scene's model with the board.
        scene: the scene (its task gives the robot's base body and the table height).
        config: the calibration settings (the board, the detector and the thresholds).
    """

    def __init__(self, model: mujoco.MjModel, scene: Scene, config: CalibrationConfig):
        self.model = model
        self.config = config
        self.table_top_z_m = scene.task.table_top_z_m
        self.board_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, BOARD_BODY)
        base_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, scene.task.robot.base_body)
        self.robot_bodies = _subtree_bodies(model, base_id)
        x0, y0, x1, y1 = config.board.plate_rect_m()
        c = config.board.centre_m()
        self.plate_corners_m = np.array([[x0, y0, 0], [x1, y0, 0], [x1, y1, 0], [x0, y1, 0]]) - c  # board body frame

    def rejection(self, data: mujoco.MjData, renderer: CameraRenderer) -> tuple[str | None, np.ndarray | None]:
        """Why the configuration in ``data`` is no view, and the corners it shows.

        Returns:
            (reason, corners_uv): reason None and the (N, 2) detected corners (pixels of the calibration
            image) for a usable view; else ``collision`` (the board too close to the table, or the robot
            touching something), ``hidden`` (the board's mask too small or cut), ``not_found`` (the board is
            not detected whole), ``detector_slip`` (a corner off the board's homography) or ``occluded``
            (something covers the board), with the corners when they were detected.
        """
        config, board_id = self.config, self.board_id
        T_world_board = T_world_body(data, board_id)
        board_low_z = float(np.min(self.plate_corners_m @ T_world_board[:3, :3].T[:, 2] + T_world_board[2, 3]))
        seg = None
        corners = None
        reason = None
        if (board_low_z < self.table_top_z_m + BOARD_TABLE_CLEARANCE_M
                or _robot_in_contact(self.model, data, self.robot_bodies)):
            reason = "collision"
        elif not _board_mask_clear(seg := renderer.segmentation_body(data), board_id):
            reason = "hidden"
        elif (corners := detect_corners(renderer.rgb(data), config.board, method=config.corner_method)) is None:
            reason = "not_found"
        elif homography_residual_px(corners, config.board) > config.max_homography_residual_px:
            reason = "detector_slip"
        elif _board_unoccluded_fraction(corners, config.board, seg, board_id) < config.min_board_fraction:
            reason = "occluded"
        return reason, corners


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
            arm cannot put the board there), then the reasons of :meth:`ViewScreen.rejection`.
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

    data = mujoco.MjData(model)
    data.qpos[qadr] = q_view
    mujoco.mj_forward(model, data)
    nominal = scene.camera_model(data, width_px=width_px, height_px=height_px)  # only to choose poses

    rng = np.random.default_rng(config.seed)
    views: list[BoardView] = []
    rejected = {"unreachable": 0, "collision": 0, "hidden": 0, "not_found": 0, "detector_slip": 0, "occluded": 0}
    screen = ViewScreen(model, scene, config)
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
                reason, corners = "unreachable", None
                if sol.converged:
                    data.qpos[qadr] = q
                    mujoco.mj_forward(model, data)
                    reason, corners = screen.rejection(data, renderer)
                if reason is not None:
                    rejected[reason] += 1
                    bar.set_postfix(rejected=sum(rejected.values()))
                    continue
                T_base_gripper = invert_transform(T_world_body(data, base_id)) @ T_world_body(data, mount_id)
                views.append(BoardView(qpos_arm=q.copy(), T_base_gripper=T_base_gripper, corners_uv=corners))
                bar.update(1)
    finally:
        bar.close()
    return views, rejected
