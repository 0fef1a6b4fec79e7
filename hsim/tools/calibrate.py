"""Calibrate a scene's perception camera from rendered images, as one would a real camera.

A checkerboard is mounted on the robot's gripper (added to the scene's MJCF spec
before compiling, see :func:`compile_with_board`). The arm is set to random joint
configurations around one that shows the board to the camera; forward kinematics
(``mj_forward``) gives the gripper pose in the robot base, as a robot's encoders
would. Each configuration is rendered at ``render_scale`` times the task's
resolution (finer corners); views where the board is not found whole, or where
something covers it, are rejected. Then, with :mod:`perception.geometry.calibration`:

- intrinsics K and distortion by ``cv2.calibrateCamera`` at the render resolution,
  scaled to the task's resolution;
- the camera in the robot base, ``T_base_cam``, by ``cv2.calibrateHandEye``
  (eye-to-hand) from the per-view board poses (``cv2.solvePnP``) and the gripper
  poses, refined over every corner's reprojection error;
- ``T_world_cam = T_world_base @ T_base_cam``, the base pose from the model.

The result is written as an OpenCV FileStorage YAML file
(:meth:`perception.geometry.camera.CameraModel.save`) and compared with the scene's own
(analytic) camera. The board's pose on the gripper is *estimated* (hand-eye), not
read from the model: only joint angles, images and the robot's kinematics are used.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from hsim.tools.calibration_board import BOARD_BODY, BOARD_GEOM_GROUP, BOARD_MATERIALS, add_board, compile_with_board, mount_body
from hsim.tools.calibration_config import CalibrationConfig
from hsim.tools.calibration_views import (
    BOARD_IK_POS_TOL_M,
    BOARD_IK_ROT_TOL_DEG,
    BOARD_TABLE_CLEARANCE_M,
    BoardView,
    ViewScreen,
    T_world_body,
    collect_views,
    sample_board_target,
)
from hsim.errors import CalibrationError, HsimError
from hsim.outputs import check_output_file
from hsim.scene import Scene, load
from perception.geometry.calibration import (
    CalibrationMathError,
    board_pose,
    calibrate_intrinsics,
    camera_deviation,
    gripper_board_from_hand_eye,
    hand_eye_eye_to_hand,
    refine_eye_to_hand,
    scale_intrinsics,
)
from perception.geometry.camera import CameraModel

CALIBRATION_SUFFIXES = (".yaml", ".yml", ".xml", ".json")  # what cv2.FileStorage writes

# The bar for `hsim calibrate` against the scene's own camera.
TOLERANCES = {
    "rms_px": 0.5,
    "focal_err_pct": 1.0,
    "principal_err_px": 2.0,
    "position_err_mm": 5.0,
    "rotation_err_deg": 0.5,
}


@dataclass(frozen=True)
class CalibrateRequest:
    """Which scene to calibrate and where the calibration goes.

    Attributes:
        scene: scene MJCF file, e.g. scenes/nut_assembly.xml.
        out: calibration file to write (OpenCV FileStorage YAML, or JSON by suffix).
    """

    scene: Path = field(metadata={"positional": True})
    out: Path = Path("runs/calibration.yaml")


# -- the calibration --------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class CameraSolution:
    """The camera solved from the calibration views (:func:`solve_camera`).

    Attributes:
        K_px: (3, 3) intrinsics at the calibration images' resolution, pixels.
        dist_coeffs: the lens distortion coefficients (OpenCV's order).
        rms_px: cv2.calibrateCamera RMS reprojection error, pixels of the calibration images.
        T_base_cam: (4, 4) the camera in the robot base, metres.
        T_gripper_board: (4, 4) the board in the mount body's frame (hand-eye estimate), metres.
        hand_eye_rms_px: reprojection RMS of every corner through the hand-eye chain, pixels.
        num_views_used: the views the solution rests on.
        num_poor_fit: views dropped because they fit much worse than the rest.
    """

    K_px: np.ndarray
    dist_coeffs: np.ndarray
    rms_px: float
    T_base_cam: np.ndarray
    T_gripper_board: np.ndarray
    hand_eye_rms_px: float
    num_views_used: int
    num_poor_fit: int = 0


def solve_camera(views: list[BoardView], config: CalibrationConfig, image_size_px: tuple[int, int]) -> CameraSolution:
    """The intrinsics, the distortion and the camera in the robot base from the accepted views.

    ``image_size_px`` is the calibration images' (width, height). Views whose reprojection RMS exceeds
    ``config.max_view_rms_factor`` times the median view's are dropped and the intrinsics estimated again;
    the hand-eye result is refined over every corner unless ``config.refine`` is False.

    Raises:
        CalibrationMathError: OpenCV cannot estimate the camera.
        CalibrationError: fewer than ``config.min_views`` views are left after dropping the poor fits.
    """
    obj = config.board.object_points()
    image_points = [v.corners_uv for v in views]
    num_poor_fit = 0
    K_cal, dist, rms_px = calibrate_intrinsics(image_points, obj, image_size_px, distortion=config.distortion)
    poses = [board_pose(p, obj, K_cal, dist) for p in image_points]
    view_rms = np.array([r for _T, r in poses])
    keep = view_rms <= config.max_view_rms_factor * float(np.median(view_rms))
    if not keep.all():  # drop views that fit much worse than the rest, re-estimate
        views = [v for v, k in zip(views, keep) if k]
        num_poor_fit = int((~keep).sum())
        if len(views) < config.min_views:
            raise CalibrationError(f"only {len(views)} board views fit the camera model (need {config.min_views})")
        image_points = [v.corners_uv for v in views]
        K_cal, dist, rms_px = calibrate_intrinsics(image_points, obj, image_size_px, distortion=config.distortion)
        poses = [board_pose(p, obj, K_cal, dist) for p in image_points]
    T_cam_board = [T for T, _r in poses]
    T_base_gripper = [v.T_base_gripper for v in views]
    T_base_cam = hand_eye_eye_to_hand(T_base_gripper, T_cam_board, method=config.hand_eye_method)
    T_gripper_board = gripper_board_from_hand_eye(T_base_gripper, T_cam_board, T_base_cam)
    # iterations=0 only measures the closed-form solution's reprojection error.
    T_base_cam, T_gripper_board, hand_eye_rms_px = refine_eye_to_hand(
        T_base_gripper, image_points, obj, K_cal, dist, T_base_cam, T_gripper_board,
        iterations=20 if config.refine else 0)
    return CameraSolution(K_px=K_cal, dist_coeffs=dist, rms_px=rms_px, T_base_cam=T_base_cam,
                          T_gripper_board=T_gripper_board, hand_eye_rms_px=hand_eye_rms_px,
                          num_views_used=len(views), num_poor_fit=num_poor_fit)


def _load_scene(scene_path: str | Path) -> Scene:
    """The scene to calibrate; a scene that cannot be loaded raises :class:`CalibrationError`."""
    try:
        return load(scene_path)
    except CalibrationError:
        raise
    except HsimError as exc:
        raise CalibrationError(f"cannot calibrate: {exc}") from None


def _reference_camera(scene: Scene) -> tuple[CameraModel, np.ndarray]:
    """The scene's analytic perception camera and the robot base pose T_world_base."""
    data = mujoco.MjData(scene.model)
    data.qpos[scene.arm_qpos_adr] = scene.task.robot.init_qpos
    mujoco.mj_forward(scene.model, data)
    base = scene.body_id(scene.task.robot.base_body)
    return scene.camera_model(data), T_world_body(data, base)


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
    scene = _load_scene(scene_path)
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
    try:
        solution = solve_camera(views, config, (W, H))
    except CalibrationMathError as exc:
        raise CalibrationError(f"calibration of camera {scene.task.camera.name!r} failed: {exc}") from None
    rejected["poor_fit"] = solution.num_poor_fit

    reference, T_world_base = _reference_camera(scene)
    measured = CameraModel(
        K=scale_intrinsics(solution.K_px, 1.0 / s), T_world_cam=T_world_base @ solution.T_base_cam, width_px=w,
        height_px=h, dist_coeffs=solution.dist_coeffs, name=scene.task.camera.name, source=str(out_path),
    )
    dev = camera_deviation(measured, reference)
    figures = {
        "rms_px": solution.rms_px,
        "focal_err_pct": dev["focal_err_pct"],
        "principal_err_px": dev["principal_err_px"],
        "position_err_mm": dev["position_err_mm"],
        "rotation_err_deg": dev["rotation_err_deg"],
    }
    extra = {**figures, "projection_rms_px": dev["rms_px"], "hand_eye_rms_px": solution.hand_eye_rms_px,
             "num_views_used": float(solution.num_views_used), "calibration_scale": float(s)}
    written = measured.save(out_path, extra=extra)
    return {
        "scene": str(scene.path),
        "camera": scene.task.camera.name,
        "out_path": str(written),
        **figures,
        "projection_rms_px": dev["rms_px"],
        "hand_eye_rms_px": solution.hand_eye_rms_px,
        "hand_eye_method": config.hand_eye_method + (" + reprojection refinement" if config.refine else ""),
        "num_views_used": solution.num_views_used,
        "num_views_rejected": sum(rejected.values()),
        "rejected_by_reason": rejected,
        "image_size": [w, h],
        "calibration_image_size": [W, H],
        "K": measured.K.tolist(),
        "dist_coeffs": measured.dist_coeffs.tolist(),
        "T_world_cam": measured.T_world_cam.tolist(),
        "T_gripper_board": solution.T_gripper_board.tolist(),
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


# The board, the views and the config are defined beside this module and importable from here too.
__all__ = [
    "BOARD_BODY", "BOARD_GEOM_GROUP", "BOARD_IK_POS_TOL_M", "BOARD_IK_ROT_TOL_DEG", "BOARD_MATERIALS",
    "BOARD_TABLE_CLEARANCE_M", "CALIBRATION_SUFFIXES", "TOLERANCES", "BoardView", "CalibrateRequest",
    "CalibrationConfig", "CameraSolution", "ViewScreen", "add_board", "calibrate_scene", "collect_views",
    "compile_with_board", "format_report", "mount_body", "sample_board_target", "solve_camera",
]
