"""Property tests of the pinhole model on random cameras (not only the scene's)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from perception.geometry.camera import (
    CameraModel,
    CameraModelError,
    T_world_cam_from_mujoco,
    intrinsics_from_fovy,
    invert_transform,
    project,
    ray_plane_point,
    rotation_angle_deg,
    sample_depth,
    zbuffer_to_depth_m,
)


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    w, x, y, z = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def random_camera(rng: np.random.Generator) -> CameraModel:
    w, h = int(rng.integers(16, 64)) * 8, int(rng.integers(16, 64)) * 8
    K = intrinsics_from_fovy(float(rng.uniform(20, 100)), w, h)
    K[0, 0] *= rng.uniform(0.9, 1.1)  # fx != fy is allowed in a measured camera
    K[0, 2] += rng.uniform(-5, 5)
    T = np.eye(4)
    T[:3, :3] = random_rotation(rng)
    T[:3, 3] = rng.uniform(-2, 2, size=3)
    return CameraModel(K=K, T_world_cam=T, width_px=w, height_px=h)


@pytest.mark.parametrize("seed", range(20))
def test_back_project_inverts_project(seed: int) -> None:
    rng = np.random.default_rng(seed)
    cam = random_camera(rng)
    pixels = rng.uniform([0, 0], [cam.width_px - 1, cam.height_px - 1], size=(100, 2))
    depth = rng.uniform(0.1, 5.0, size=100)
    points = cam.back_project(pixels, depth)
    uv, z = cam.project(points)
    np.testing.assert_allclose(uv, pixels, atol=1e-8)
    np.testing.assert_allclose(z, depth, rtol=1e-10)
    # and the other way round
    uv2, z2 = cam.project(points)
    np.testing.assert_allclose(cam.back_project(uv2, z2), points, atol=1e-9)


def test_points_behind_camera_have_no_pixel() -> None:
    cam = random_camera(np.random.default_rng(1))
    behind = cam.back_project(np.array([[10.0, 10.0]]), np.array([1.0]))
    mirrored = 2 * cam.T_world_cam[:3, 3] - behind  # point reflected through the optical centre
    uv, z = cam.project(mirrored)
    assert z[0] < 0 and np.all(np.isnan(uv))


def test_principal_point_is_on_optical_axis() -> None:
    cam = random_camera(np.random.default_rng(2))
    p = cam.back_project(cam.K[:2, 2][None], np.array([2.0]))[0]
    axis = cam.T_world_cam[:3, 2]
    np.testing.assert_allclose(p, cam.T_world_cam[:3, 3] + 2.0 * axis, atol=1e-12)


def test_intrinsics_from_fovy_matches_the_fov() -> None:
    K = intrinsics_from_fovy(60.0, 200, 100)
    # the top row's upper edge (v = -0.5) is fovy/2 above the axis
    angle = math.degrees(math.atan((K[1, 2] + 0.5) / K[1, 1]))
    assert angle == pytest.approx(30.0)
    assert K[0, 0] == K[1, 1]
    assert (K[0, 2], K[1, 2]) == (99.5, 49.5)
    with pytest.raises(CameraModelError):
        intrinsics_from_fovy(0.0, 10, 10)


def test_mujoco_frame_conversion() -> None:
    # A MuJoCo camera at the origin with identity orientation looks down world -z, y up.
    T = T_world_cam_from_mujoco(np.zeros(3), np.eye(3))
    np.testing.assert_allclose(T[:3, 2], [0, 0, -1])  # optical axis
    np.testing.assert_allclose(T[:3, 1], [0, -1, 0])  # image down = world -y
    K = intrinsics_from_fovy(90.0, 64, 64)
    uv, z = project(np.array([[0.0, 0.5, -1.0]]), K, T)  # above the axis in world y
    assert z[0] == pytest.approx(1.0) and uv[0, 1] < K[1, 2]  # appears in the upper half of the image


def test_invert_transform_round_trip() -> None:
    rng = np.random.default_rng(3)
    T = np.eye(4)
    T[:3, :3] = random_rotation(rng)
    T[:3, 3] = rng.normal(size=3)
    np.testing.assert_allclose(invert_transform(T) @ T, np.eye(4), atol=1e-12)
    assert rotation_angle_deg(T[:3, :3], T[:3, :3]) == pytest.approx(0.0, abs=1e-6)


def test_sample_depth_is_exact_on_planes() -> None:
    """Inverse-depth bilinear interpolation reproduces a tilted plane's depth at any sub-pixel point."""
    rng = np.random.default_rng(4)
    K = intrinsics_from_fovy(50.0, 64, 48)
    T = np.eye(4)
    n_cam = np.array([0.2, -0.3, 1.0])  # plane n . p = 1 in the camera frame
    rows, cols = np.mgrid[0:48, 0:64]
    rays = np.stack([cols, rows, np.ones_like(cols)], -1) @ np.linalg.inv(K).T
    depth_img = 1.0 / (rays @ n_cam)
    uv = rng.uniform([0, 0], [63, 47], size=(200, 2))
    rays_uv = np.concatenate([uv, np.ones((200, 1))], 1) @ np.linalg.inv(K).T
    np.testing.assert_allclose(sample_depth(depth_img, uv, edge_tolerance_m=0.05), 1.0 / (rays_uv @ n_cam), rtol=1e-9)
    assert np.isnan(sample_depth(depth_img, np.array([[-3.0, 4.0], [np.nan, 1.0]]))).all()
    del T


def test_sample_depth_uses_nearest_across_edges() -> None:
    depth = np.ones((4, 4))
    depth[:, 2:] = 3.0  # a step: interpolating would invent depth 2.0
    assert sample_depth(depth, np.array([[1.4, 1.0]]))[0] == 1.0
    assert sample_depth(depth, np.array([[1.6, 1.0]]))[0] == 3.0


def test_ray_plane_point_lies_on_the_plane_and_the_ray() -> None:
    cam = random_camera(np.random.default_rng(5))
    p_true = cam.T_world_cam[:3, 3] + cam.T_world_cam[:3, 2] * 1.5 + np.array([0.1, -0.2, 0.0])
    uv, _ = cam.project(p_true)
    p = ray_plane_point(uv, float(p_true[2]), cam.K, cam.T_world_cam)
    np.testing.assert_allclose(p[0], p_true, atol=1e-9)


def test_zbuffer_conversion_end_points() -> None:
    assert zbuffer_to_depth_m(np.array(0.0), 0.01, 10.0) == pytest.approx(0.01)
    assert zbuffer_to_depth_m(np.array(1.0), 0.01, 10.0) == pytest.approx(10.0)


def test_camera_model_validates() -> None:
    with pytest.raises(CameraModelError, match="focal"):
        CameraModel(K=np.zeros((3, 3)), T_world_cam=np.eye(4), width_px=8, height_px=8)
    bad = np.eye(4)
    bad[0, 0] = -1
    with pytest.raises(CameraModelError, match="rotation"):
        CameraModel(K=intrinsics_from_fovy(45, 8, 8), T_world_cam=bad, width_px=8, height_px=8)


def test_calibration_file_round_trip(tmp_path) -> None:
    cam = random_camera(np.random.default_rng(6))
    path = cam.save(tmp_path / "cal.yaml", extra={"rms_px": 0.1})
    loaded = CameraModel.load(path)
    np.testing.assert_allclose(loaded.K, cam.K)
    np.testing.assert_allclose(loaded.T_world_cam, cam.T_world_cam)
    assert (loaded.width_px, loaded.height_px) == (cam.width_px, cam.height_px)
    with pytest.raises(CameraModelError, match="does not exist"):
        CameraModel.load(tmp_path / "missing.yaml")
