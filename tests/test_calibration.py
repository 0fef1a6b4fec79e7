"""Calibration: the OpenCV maths on synthetic data, and the scene's camera end to end.

Unit tests use known random cameras and poses (seeded): project a board with
``cv2.projectPoints`` plus a little pixel noise and recover K, the board pose and the
eye-to-hand transform. The end-to-end test renders the scene and checks the issue's
bar against the scene's own camera; the CLI test checks ``--json`` prints one object.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from perception.geometry.calibration import (
    CalibrationMathError,
    Checkerboard,
    board_pose,
    calibrate_intrinsics,
    camera_deviation,
    detect_corners,
    gripper_board_from_hand_eye,
    hand_eye_eye_to_hand,
    homography_residual_px,
    refine_eye_to_hand,
    rvec_tvec_from_transform,
    scale_intrinsics,
    transform_from_rvec_tvec,
)
from perception.geometry.camera import CameraModel, intrinsics_from_fovy, invert_transform, rotation_angle_deg

REPO = Path(__file__).resolve().parents[1]
SCENE = REPO / "scenes" / "nut_assembly.xml"
BOARD = Checkerboard(inner_cols=9, inner_rows=6, square_m=0.02, margin_m=0.02)


# -- helpers -----------------------------------------------------------------------


def random_rotation(rng: np.random.Generator, max_angle_rad: float) -> np.ndarray:
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    return cv2.Rodrigues(axis * rng.uniform(0, max_angle_rad))[0]


def random_transform(rng: np.random.Generator, max_angle_rad: float, t_scale_m: float) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = random_rotation(rng, max_angle_rad)
    T[:3, 3] = rng.uniform(-t_scale_m, t_scale_m, 3)
    return T


def random_camera(rng: np.random.Generator, w: int = 640, h: int = 480) -> np.ndarray:
    f = rng.uniform(450, 900)
    return np.array([[f * rng.uniform(0.98, 1.02), 0, (w - 1) / 2 + rng.uniform(-15, 15)],
                     [0, f, (h - 1) / 2 + rng.uniform(-15, 15)], [0, 0, 1]])


def board_view_in_camera(rng: np.random.Generator) -> np.ndarray:
    """T_cam_board: the board 0.35-0.6 m in front, roughly facing the camera, tilted."""
    R = random_rotation(rng, math.radians(40))
    T = np.eye(4)
    T[:3, :3] = R
    centre = np.array([rng.uniform(-0.05, 0.05), rng.uniform(-0.04, 0.04), rng.uniform(0.35, 0.6)])
    T[:3, 3] = centre - R @ BOARD.centre_m()
    return T


def project(T_cam_board: np.ndarray, K: np.ndarray, dist: np.ndarray | None = None) -> np.ndarray:
    rvec, tvec = rvec_tvec_from_transform(T_cam_board)
    uv, _ = cv2.projectPoints(BOARD.object_points(), rvec, tvec, K, np.zeros(5) if dist is None else dist)
    return uv.reshape(-1, 2)


def draw_board(K: np.ndarray, T_cam_board: np.ndarray, w: int, h: int, supersample: int = 4) -> np.ndarray:
    """A grey image of the board seen by camera K at T_cam_board (anti-aliased)."""
    ppm = 4000.0  # board image pixels per metre
    x0, y0, x1, y1 = BOARD.plate_rect_m()
    bw, bh = int(round((x1 - x0) * ppm)), int(round((y1 - y0) * ppm))
    tex = np.full((bh, bw), 255, np.uint8)
    for i in range(BOARD.squares[0]):
        for j in range(BOARD.squares[1]):
            if BOARD.is_black(i, j):
                a0, b0, a1, b1 = BOARD.square_rect_m(i, j)
                tex[int(round((b0 - y0) * ppm)):int(round((b1 - y0) * ppm)),
                    int(round((a0 - x0) * ppm)):int(round((a1 - x0) * ppm))] = 0
    # texture pixel (c, r) centre <-> board point (x0 + (c + 0.5)/ppm, y0 + (r + 0.5)/ppm)
    A = np.array([[1 / ppm, 0, x0 + 0.5 / ppm], [0, 1 / ppm, y0 + 0.5 / ppm], [0, 0, 1]])
    S = np.array([[supersample, 0, (supersample - 1) / 2], [0, supersample, (supersample - 1) / 2], [0, 0, 1]])
    H = S @ K @ np.column_stack([T_cam_board[:3, 0], T_cam_board[:3, 1], T_cam_board[:3, 3]]) @ A
    big = cv2.warpPerspective(tex, H, (w * supersample, h * supersample), flags=cv2.INTER_LINEAR, borderValue=128)
    return cv2.resize(big, (w, h), interpolation=cv2.INTER_AREA)


# -- board and corners ----------------------------------------------------------------


def test_board_rejects_symmetric_and_bad_sizes() -> None:
    with pytest.raises(CalibrationMathError, match="parity"):
        Checkerboard(inner_cols=8, inner_rows=6)
    with pytest.raises(CalibrationMathError, match="-0.01"):
        Checkerboard(square_m=-0.01)
    pts = BOARD.object_points()
    assert pts.shape == (54, 3)
    assert np.allclose(pts[1] - pts[0], [BOARD.square_m, 0, 0])  # along a row first
    assert np.allclose(pts[9] - pts[0], [0, BOARD.square_m, 0])


@pytest.mark.parametrize(("method", "max_err_px"), [("subpix", 0.2), ("sb", 0.5)])
def test_detect_corners_subpixel_and_ordered(method: str, max_err_px: float) -> None:
    rng = np.random.default_rng(1)
    K = np.array([[700.0, 0, 319.5], [0, 700.0, 239.5], [0, 0, 1]])
    for k in range(4):
        T = board_view_in_camera(rng)
        if k % 2:  # a half turn about the viewing axis: the detector's start corner flips
            R_half = np.diag([-1.0, -1.0, 1.0])
            c = T[:3, :3] @ BOARD.centre_m() + T[:3, 3]
            T[:3, :3] = R_half @ T[:3, :3]
            T[:3, 3] = R_half @ c - T[:3, :3] @ BOARD.centre_m()
        img = draw_board(K, T, 640, 480)
        uv = detect_corners(img, BOARD, method=method)
        assert uv is not None
        err = np.linalg.norm(uv - project(T, K), axis=1)
        assert err.mean() < 0.15 and err.max() < max_err_px, f"view {k}: corner error up to {err.max():.3f} px"
        assert homography_residual_px(uv, BOARD) < max_err_px


def test_detect_corners_none_without_board() -> None:
    img = np.full((240, 320, 3), 200, np.uint8)
    assert detect_corners(img, BOARD) is None


def test_homography_residual_flags_a_slipped_corner() -> None:
    rng = np.random.default_rng(2)
    K = random_camera(rng)
    uv = project(board_view_in_camera(rng), K)
    assert homography_residual_px(uv, BOARD) < 1e-3
    uv[17] += [3.0, -2.0]
    assert homography_residual_px(uv, BOARD) > 2.0


# -- intrinsics, poses ------------------------------------------------------------------


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_calibrate_intrinsics_recovers_random_camera(seed: int) -> None:
    rng = np.random.default_rng(seed)
    K = random_camera(rng)
    dist = np.array([rng.uniform(-0.2, 0.2), rng.uniform(-0.1, 0.1), 0, 0, 0])
    views = [board_view_in_camera(rng) for _ in range(15)]
    image_points = [project(T, K, dist) + rng.normal(0, 0.05, (BOARD.num_corners, 2)) for T in views]
    K_est, dist_est, rms_px = calibrate_intrinsics(image_points, BOARD.object_points(), (640, 480), distortion="radial")
    assert rms_px < 0.1
    assert abs(K_est[0, 0] / K[0, 0] - 1) < 0.005 and abs(K_est[1, 1] / K[1, 1] - 1) < 0.005
    assert np.hypot(*(K_est[:2, 2] - K[:2, 2])) < 1.5
    assert abs(dist_est[0] - dist[0]) < 0.02
    # the board poses follow
    for T, uv in zip(views[:3], image_points[:3]):
        T_est, view_rms = board_pose(uv, BOARD.object_points(), K_est, dist_est)
        assert view_rms < 0.15
        assert np.linalg.norm(T_est[:3, 3] - T[:3, 3]) < 2e-3
        assert rotation_angle_deg(T_est[:3, :3], T[:3, :3]) < 0.2


def test_calibrate_intrinsics_validates() -> None:
    with pytest.raises(CalibrationMathError, match=">= 3 views"):
        calibrate_intrinsics([np.zeros((54, 2))], BOARD.object_points(), (640, 480))
    with pytest.raises(CalibrationMathError, match="distortion"):
        calibrate_intrinsics([np.zeros((54, 2))] * 3, BOARD.object_points(), (640, 480), distortion="fisheye")


def test_scale_intrinsics_matches_mujoco_camera_at_other_resolution() -> None:
    for fovy in (30.0, 44.0, 70.0):
        K512 = intrinsics_from_fovy(fovy, 512, 384)
        assert np.allclose(scale_intrinsics(K512, 0.25), intrinsics_from_fovy(fovy, 128, 96))
        assert np.allclose(scale_intrinsics(scale_intrinsics(K512, 0.25), 4.0), K512)


def test_camera_deviation_figures() -> None:
    rng = np.random.default_rng(3)
    K = random_camera(rng)
    T = random_transform(rng, math.pi, 1.0)
    ref = CameraModel(K=K, T_world_cam=T, width_px=640, height_px=480)
    assert all(v < 1e-5 for v in camera_deviation(ref, ref).values())
    K2 = K.copy()
    K2[0, 0] *= 1.01
    K2[1, 2] += 1.5
    T2 = T.copy()
    T2[:3, 3] += np.array([0.003, 0.0, -0.004])
    T2[:3, :3] = T[:3, :3] @ cv2.Rodrigues(np.array([0.0, math.radians(0.3), 0.0]))[0]
    dev = camera_deviation(CameraModel(K=K2, T_world_cam=T2, width_px=640, height_px=480), ref)
    assert dev["focal_err_pct"] == pytest.approx(1.0)
    assert dev["principal_err_px"] == pytest.approx(1.5)
    assert dev["position_err_mm"] == pytest.approx(5.0)
    assert dev["rotation_err_deg"] == pytest.approx(0.3)
    assert dev["rms_px"] > 1.0
    with pytest.raises(CalibrationMathError, match="resolution"):
        camera_deviation(CameraModel(K=K, T_world_cam=T, width_px=320, height_px=240), ref)


# -- hand-eye ---------------------------------------------------------------------------


def eye_to_hand_rig(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray, list[np.ndarray], list[np.ndarray]]:
    """Known T_base_cam and T_gripper_board; gripper poses that show the board to the camera."""
    T_base_cam = random_transform(rng, math.pi, 1.0)
    T_gripper_board = random_transform(rng, math.pi, 0.15)
    T_cam_board = [board_view_in_camera(rng) for _ in range(n)]
    T_base_gripper = [T_base_cam @ Tc @ invert_transform(T_gripper_board) for Tc in T_cam_board]
    return T_base_cam, T_gripper_board, T_base_gripper, T_cam_board


@pytest.mark.parametrize("method", ["park", "tsai", "horaud", "andreff", "daniilidis"])
def test_hand_eye_eye_to_hand_exact(method: str) -> None:
    rng = np.random.default_rng(4)
    T_base_cam, T_gripper_board, T_base_gripper, T_cam_board = eye_to_hand_rig(rng, 12)
    est = hand_eye_eye_to_hand(T_base_gripper, T_cam_board, method=method)
    assert np.linalg.norm(est[:3, 3] - T_base_cam[:3, 3]) < 1e-4
    assert rotation_angle_deg(est[:3, :3], T_base_cam[:3, :3]) < 1e-3
    T_gb = gripper_board_from_hand_eye(T_base_gripper, T_cam_board, est)
    assert np.linalg.norm(T_gb[:3, 3] - T_gripper_board[:3, 3]) < 1e-4


def test_hand_eye_needs_the_inverted_gripper_poses() -> None:
    """Feeding T_base_gripper straight (the eye-in-hand recipe) does not give T_base_cam."""
    import perception.geometry.calibration as calib

    rng = np.random.default_rng(5)
    T_base_cam, _, T_base_gripper, T_cam_board = eye_to_hand_rig(rng, 12)
    R, t = cv2.calibrateHandEye([T[:3, :3] for T in T_base_gripper], [T[:3, 3] for T in T_base_gripper],
                                [T[:3, :3] for T in T_cam_board], [T[:3, 3] for T in T_cam_board],
                                method=calib.HAND_EYE_METHODS["park"])
    assert np.linalg.norm(np.ravel(t) - T_base_cam[:3, 3]) > 0.01


def test_hand_eye_validates() -> None:
    with pytest.raises(CalibrationMathError, match=">= 3 poses"):
        hand_eye_eye_to_hand([np.eye(4)] * 2, [np.eye(4)] * 2)
    with pytest.raises(CalibrationMathError, match="method"):
        hand_eye_eye_to_hand([np.eye(4)] * 3, [np.eye(4)] * 3, method="magic")


def test_refine_eye_to_hand_fits_the_pixels() -> None:
    rng = np.random.default_rng(6)
    K = random_camera(rng)
    T_base_cam, T_gripper_board, T_base_gripper, T_cam_board = eye_to_hand_rig(rng, 15)
    image_points = [project(Tc, K) + rng.normal(0, 0.1, (BOARD.num_corners, 2)) for Tc in T_cam_board]
    # start from a perturbed guess: 5 mm / 1 degree off
    guess_cam = T_base_cam @ transform_from_rvec_tvec(np.radians([1.0, -0.5, 0.5]), [0.005, -0.003, 0.004])
    guess_board = T_gripper_board @ transform_from_rvec_tvec(np.radians([-0.5, 1.0, 0.0]), [0.003, 0.002, -0.004])
    est_cam, est_board, rms_px = refine_eye_to_hand(T_base_gripper, image_points, BOARD.object_points(), K, None,
                                                    guess_cam, guess_board)
    _, _, rms_truth_px = refine_eye_to_hand(T_base_gripper, image_points, BOARD.object_points(), K, None,
                                            T_base_cam, T_gripper_board, iterations=0)
    assert rms_px <= rms_truth_px + 1e-9  # as good a fit as the true poses (noise 0.1 px per axis)
    assert np.linalg.norm(est_cam[:3, 3] - T_base_cam[:3, 3]) < 1e-3
    assert rotation_angle_deg(est_cam[:3, :3], T_base_cam[:3, :3]) < 0.05
    assert np.linalg.norm(est_board[:3, 3] - T_gripper_board[:3, 3]) < 1e-3


# -- the scene, end to end ------------------------------------------------------------------


def test_config_rejects_bad_values() -> None:
    from hsim.tools.calibrate import CalibrationConfig
    from hsim.errors import InvalidConfig

    with pytest.raises(InvalidConfig, match="num_poses.*got 2"):
        CalibrationConfig(num_poses=2)
    with pytest.raises(InvalidConfig, match="render_scale.*got 0"):
        CalibrationConfig(render_scale=0)
    with pytest.raises(InvalidConfig, match="hand_eye_method"):
        CalibrationConfig(hand_eye_method="magic")
    assert CalibrationConfig(num_poses=6).min_views == 6


def test_calibrate_scene_errors(tmp_path: Path) -> None:
    from hsim.tools.calibrate import CalibrationConfig, calibrate_scene
    from hsim.errors import CalibrationError

    with pytest.raises(CalibrationError, match="does not exist"):
        calibrate_scene(tmp_path / "missing.xml", out_path=tmp_path / "c.yaml")
    with pytest.raises(CalibrationError, match="no body 'no_such_body'"):
        calibrate_scene(SCENE, out_path=tmp_path / "c.yaml", config=CalibrationConfig(mount_body="no_such_body"))
    # A board mounted 3 m from the gripper can never be shown to the camera.
    far = CalibrationConfig(num_poses=5, board_pos_m=(0.0, 3.0, 0.0), max_tries_per_pose=2)
    with pytest.raises(CalibrationError, match=r"only 0 of 10 board views"):
        calibrate_scene(SCENE, out_path=tmp_path / "c.yaml", config=far)
    assert not (tmp_path / "c.yaml").exists()


def test_cli_calibrate_json_meets_the_bar(tmp_path: Path) -> None:
    """The issue's bar: rms < 0.5 px, focal < 1 %, principal < 2 px, position < 5 mm, rotation < 0.5 deg."""
    out = tmp_path / "calibration.yaml"
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    proc = subprocess.run([sys.executable, "-m", "hsim", "calibrate", str(SCENE), "--json", "--poses", "15",
                           "--seed", "0", "--out", str(out)], capture_output=True, text=True, env=env, cwd=REPO, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    report = json.loads(proc.stdout)  # exactly one JSON object on stdout
    assert isinstance(report, dict)
    assert report["rms_px"] < 0.5
    assert report["focal_err_pct"] < 1.0
    assert report["principal_err_px"] < 2.0
    assert report["position_err_mm"] < 5.0
    assert report["rotation_err_deg"] < 0.5
    assert report["within_tolerances"] is True
    assert report["num_views_used"] >= 12 and report["image_size"] == [128, 128]
    assert report["camera"] == "hsim_perception"
    # the file is an OpenCV FileStorage calibration that loads back as the reported camera
    cam = CameraModel.load(out)
    assert (cam.width_px, cam.height_px) == (128, 128)
    assert np.allclose(cam.K, report["K"]) and np.allclose(cam.T_world_cam, report["T_world_cam"])
    fs = cv2.FileStorage(str(out), cv2.FILE_STORAGE_READ)
    assert fs.getNode("rms_px").real() == pytest.approx(report["rms_px"])
    assert fs.getNode("position_err_mm").real() == pytest.approx(report["position_err_mm"])
    fs.release()


def test_cli_calibrate_missing_scene_is_one_line(tmp_path: Path) -> None:
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    proc = subprocess.run([sys.executable, "-m", "hsim", "calibrate", str(tmp_path / "nope.xml"), "--json"],
                          capture_output=True, text=True, env=env, cwd=REPO, timeout=120)
    assert proc.returncode != 0
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "nope.xml" in lines[0] and "Traceback" not in proc.stderr
    assert proc.stdout == ""
