"""Properties of the top-down heightmap (perception.geometry.heightmap), on analytic scenes and the nut assembly scene."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from perception.geometry.camera import back_project, intrinsics_from_fovy
from perception.geometry.heightmap import (
    Heightmap,
    HeightmapError,
    HeightmapSpec,
    InvalidHeightmapSpec,
    fill_nearest,
    heightmap_from_rgbd,
    heightmap_point_world,
    heightmap_uv_to_world_xy,
    rigid_transform_2d,
    transform_uv,
    warp_heightmap,
    world_to_heightmap_uv,
)

FLOOR_Z_M = 0.82
SPEC = HeightmapSpec(x_range_m=(-0.3, 0.3), y_range_m=(-0.25, 0.35), cell_m=0.005, floor_z_m=FLOOR_Z_M)


# -- analytic scenes -------------------------------------------------------------


def look_at(eye: np.ndarray, target: np.ndarray) -> np.ndarray:
    """T_world_cam (OpenCV: x right, y down, z forward) of a camera at ``eye`` looking at ``target``."""
    z = (target - eye) / np.linalg.norm(target - eye)
    x = np.cross(z, [1.0, 0.0, 0.0])  # image right; never parallel: cameras here look mostly down
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    T = np.eye(4)
    T[:3, :3] = np.stack([x, y, z], axis=1)
    T[:3, 3] = eye
    return T


def oblique_camera(rng: np.random.Generator, size_px: int = 128) -> tuple[np.ndarray, np.ndarray]:
    """A random camera 0.6-0.9 m above the floor, 25-50 degrees off vertical, looking at the grid."""
    target = np.array([rng.uniform(-0.05, 0.05), rng.uniform(0.0, 0.1), FLOOR_Z_M])
    tilt, azimuth, dist = rng.uniform(math.radians(25), math.radians(50)), rng.uniform(0, 2 * math.pi), rng.uniform(0.8, 1.1)
    eye = target + dist * np.array([math.sin(tilt) * math.cos(azimuth), math.sin(tilt) * math.sin(azimuth), math.cos(tilt)])
    return intrinsics_from_fovy(float(rng.uniform(40, 55)), size_px, size_px), look_at(eye, target)


def world_rays(K: np.ndarray, T_world_cam: np.ndarray, h: int, w: int) -> np.ndarray:
    """(h*w, 3) world directions of the pixel rays, scaled so that camera z = 1 (depth = ray parameter)."""
    v, u = np.mgrid[0:h, 0:w].astype(np.float64)
    uv1 = np.stack([u.ravel(), v.ravel(), np.ones(h * w)], axis=1)
    return (uv1 @ np.linalg.inv(K).T) @ T_world_cam[:3, :3].T


def render_box(K: np.ndarray, T_world_cam: np.ndarray, size_px: int, box_center_xy: np.ndarray,
               box_half_m: np.ndarray, box_height_m: float, yaw_rad: float = 0.0,
               plane_z_m: float = FLOOR_Z_M) -> tuple[np.ndarray, np.ndarray]:
    """Ray-cast a yawed box standing on the plane z = plane_z_m: depth_m (h, w) and rgb (h, w, 3).

    The box is red (200, 30, 30), the floor grey (128, 128, 128).
    """
    d = world_rays(K, T_world_cam, size_px, size_px)
    o = T_world_cam[:3, 3]
    s_plane = (plane_z_m - o[2]) / d[:, 2]
    s_plane[s_plane <= 0] = np.inf
    # Slab test in the box frame (rotated by -yaw about the box's vertical axis).
    c, s = math.cos(-yaw_rad), math.sin(-yaw_rad)
    Rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    centre = np.array([box_center_xy[0], box_center_xy[1], plane_z_m + box_height_m / 2])
    o_b = Rz @ (o - centre)
    d_b = d @ Rz.T
    half = np.array([box_half_m[0], box_half_m[1], box_height_m / 2])
    with np.errstate(divide="ignore", invalid="ignore"):
        t1, t2 = (-half - o_b) / d_b, (half - o_b) / d_b
    t_near = np.minimum(t1, t2).max(axis=1)
    t_far = np.maximum(t1, t2).min(axis=1)
    hit = (t_far >= t_near) & (t_near > 0)
    depth = np.where(hit, np.minimum(t_near, s_plane), s_plane)
    rgb = np.full((depth.size, 3), 128, dtype=np.uint8)
    rgb[hit & (t_near <= s_plane)] = (200, 30, 30)
    depth[~np.isfinite(depth)] = 0.0  # sky: no depth, dropped
    return depth.reshape(size_px, size_px).astype(np.float32), rgb.reshape(size_px, size_px, 3)


def random_spec(rng: np.random.Generator) -> HeightmapSpec:
    cell = float(rng.choice([0.0025, 0.004, 0.005, 0.01]))
    x0, y0 = rng.uniform(-1, 1, size=2)
    h, w = rng.integers(8, 200, size=2)
    return HeightmapSpec(x_range_m=(x0, x0 + h * cell), y_range_m=(y0, y0 + w * cell), cell_m=cell,
                         floor_z_m=float(rng.uniform(0, 1)), max_height_m=float(rng.uniform(0.05, 0.5)))


# -- the grid --------------------------------------------------------------------


def test_uv_world_round_trip_and_layout():
    rng = np.random.default_rng(0)
    for _ in range(50):
        spec = random_spec(rng)
        (x0, x1), (y0, y1) = spec.x_range_m, spec.y_range_m
        xy = np.stack([rng.uniform(x0 - 0.1, x1 + 0.1, 100), rng.uniform(y0 - 0.1, y1 + 0.1, 100)], axis=1)
        uv = world_to_heightmap_uv(xy, spec)
        np.testing.assert_allclose(heightmap_uv_to_world_xy(uv, spec), xy, atol=1e-12)
        uv2 = rng.uniform(-5, 200, size=(100, 2))
        np.testing.assert_allclose(world_to_heightmap_uv(heightmap_uv_to_world_xy(uv2, spec), spec), uv2, atol=1e-9)
        h, w = spec.shape_hw
        # The grid's corners are the image's outer pixel edges: (x1, y1) top-left, (x0, y0) bottom-right.
        np.testing.assert_allclose(world_to_heightmap_uv([[x1, y1], [x0, y0]], spec), [[-0.5, -0.5], [w - 0.5, h - 0.5]],
                                   atol=1e-9)
    # +x up the image, +y to the left, and not mirrored: the Jacobian to screen axes (u right, -v up) is a rotation.
    J = (world_to_heightmap_uv([[0.01, 0.0], [0.0, 0.01]], SPEC) - world_to_heightmap_uv([[0.0, 0.0]], SPEC)) / 0.01
    np.testing.assert_allclose(J, [[0.0, -1 / SPEC.cell_m], [-1 / SPEC.cell_m, 0.0]], atol=1e-9)  # rows: d/dx, d/dy
    screen = np.stack([J[:, 0], -J[:, 1]], axis=1)
    assert np.linalg.det(screen) > 0


@pytest.mark.parametrize(
    ("kwargs", "needle"),
    [
        ({"x_range_m": (0.3, -0.26)}, "x_range_m must be finite with min < max, got (0.3, -0.26)"),
        ({"y_range_m": (0.1, 0.1)}, "y_range_m must be finite with min < max, got (0.1, 0.1)"),
        ({"x_range_m": (0.1,)}, "x_range_m must be a pair"),
        ({"y_range_m": (0.0, float("nan"))}, "nan"),
        ({"cell_m": 0.0}, "cell_m must be positive, got 0.0"),
        ({"cell_m": -0.005}, "cell_m must be positive, got -0.005"),
        ({"cell_m": float("inf")}, "cell_m must be a finite number of metres, got inf"),
        ({"floor_z_m": float("nan")}, "floor_z_m must be a finite number of metres, got nan"),
        ({"floor_z_m": "0.82"}, "floor_z_m must be a finite number of metres, got '0.82'"),
        ({"max_height_m": 0.0}, "max_height_m must be positive, got 0.0"),
        ({"y_range_m": (-0.25, 0.352)}, "y_range_m (-0.25, 0.352) is not a whole number of cells of 0.005 m"),
    ],
)
def test_bad_spec_rejected_with_the_value(kwargs, needle):
    base = {"x_range_m": (-0.3, 0.3), "y_range_m": (-0.25, 0.35), "cell_m": 0.005, "floor_z_m": FLOOR_Z_M}
    with pytest.raises(InvalidHeightmapSpec) as err:
        HeightmapSpec(**{**base, **kwargs})
    assert isinstance(err.value, HeightmapError) and isinstance(err.value, ValueError)
    assert needle in str(err.value)


def _nut_assembly_spec() -> HeightmapSpec:
    from hsim.world.task import load_task

    from tests.conftest import REPO

    return load_task(REPO / "scenes" / "nut_assembly.task.json").camera.heightmap


def test_nut_assembly_spec_covers_the_task():
    """Both nuts anywhere in the widened placement range with their handles, and both pegs, lie inside."""
    NUT_ASSEMBLY_SPEC = _nut_assembly_spec()
    h, w = NUT_ASSEMBLY_SPEC.shape_hw
    assert (h % 8, w % 8) == (0, 0) and NUT_ASSEMBLY_SPEC.cell_m == 0.005
    assert NUT_ASSEMBLY_SPEC.floor_z_m == FLOOR_Z_M and NUT_ASSEMBLY_SPEC.max_height_m > 0.13  # peg tops
    reach = 0.08  # handle from nut centre
    corners = [(x, s * y) for x in (-0.165 - reach, -0.06 + reach) for y in (0.06 - reach, 0.275 + reach) for s in (1, -1)]
    pegs = [(0.23 + dx, sy * 0.10 + dy) for sy in (1, -1) for dx in (-0.02, 0.02) for dy in (-0.02, 0.02)]
    uv = world_to_heightmap_uv(np.array(corners + pegs), NUT_ASSEMBLY_SPEC)
    assert np.all((uv > -0.5) & (uv < np.array([w, h]) - 0.5))


def test_bad_inputs_rejected():
    depth = np.ones((8, 8), np.float32)
    K, T = intrinsics_from_fovy(45, 8, 8), np.eye(4)
    with pytest.raises(HeightmapError, match=r"depth_m must be an \(h, w\) image, got shape \(8, 8, 1\)"):
        heightmap_from_rgbd(depth[..., None], K, T, SPEC)
    with pytest.raises(HeightmapError, match=r"rgb must be uint8 of shape \(8, 8, 3\).*\(4, 8, 3\)"):
        heightmap_from_rgbd(depth, K, T, SPEC, rgb=np.zeros((4, 8, 3), np.uint8))
    with pytest.raises(HeightmapError, match="K must be"):
        heightmap_from_rgbd(depth, -K, T, SPEC)
    with pytest.raises(HeightmapError, match="interpolation"):
        warp_heightmap(heightmap_from_rgbd(depth, K, T, SPEC), np.eye(2, 3), interpolation="cubic")  # type: ignore[arg-type]


# -- reprojection ----------------------------------------------------------------


def test_keeps_the_highest_point_per_cell_and_its_colour():
    """Against a per-cell brute force over perception.geometry.camera.back_project, with invalid depths mixed in."""
    rng = np.random.default_rng(1)
    for _ in range(5):
        K, T = oblique_camera(rng, size_px=48)
        depth = rng.uniform(0.6, 1.4, size=(48, 48)).astype(np.float32)
        bad = rng.random(depth.shape) < 0.1
        depth[bad] = rng.choice([0.0, -1.0, np.nan, np.inf], size=int(bad.sum()))
        rgb = rng.integers(0, 256, size=(48, 48, 3), dtype=np.uint8)
        hm = heightmap_from_rgbd(depth, K, T, SPEC, rgb=rgb)

        v, u = np.mgrid[0:48, 0:48]
        ok = np.isfinite(depth.ravel()) & (depth.ravel() > 0)
        p = back_project(np.stack([u.ravel(), v.ravel()], axis=1)[ok], depth.ravel()[ok], K, T)
        colours = rgb.reshape(-1, 3)[ok]
        hh, ww = SPEC.shape_hw
        r = np.floor((SPEC.x_range_m[1] - p[:, 0]) / SPEC.cell_m).astype(int)
        c = np.floor((SPEC.y_range_m[1] - p[:, 1]) / SPEC.cell_m).astype(int)
        inside = (r >= 0) & (r < hh) & (c >= 0) & (c < ww)
        assert inside.sum() > 100
        expect_h = np.full((hh, ww), -np.inf)
        expect_rgb = np.zeros((hh, ww, 3), np.uint8)
        for i in np.flatnonzero(inside):
            z = min(max(p[i, 2] - FLOOR_Z_M, 0.0), SPEC.max_height_m)
            if z > expect_h[r[i], c[i]]:
                expect_h[r[i], c[i]] = z
                expect_rgb[r[i], c[i]] = colours[i]
        observed = np.isfinite(expect_h)
        np.testing.assert_array_equal(hm.observed, observed)
        np.testing.assert_allclose(hm.height_m[observed], expect_h[observed], atol=1e-6)
        assert hm.height_m.dtype == np.float32 and hm.rgb is not None and hm.rgb.dtype == np.uint8
        # Clipped heights tie at 0 or max_height_m; their colour may be any of the tied points'.
        untied = observed & (expect_h > 0) & (expect_h < SPEC.max_height_m)
        np.testing.assert_array_equal(hm.rgb[untied], expect_rgb[untied])
        assert 0.0 <= hm.height_m.min() and hm.height_m.max() <= SPEC.max_height_m


def test_fill_takes_the_nearest_observed_cell():
    rng = np.random.default_rng(2)
    for density in (0.02, 0.3, 0.9):
        observed = rng.random((30, 40)) < density
        values = rng.random((30, 40)).astype(np.float32)
        colour = rng.integers(0, 256, size=(30, 40, 3), dtype=np.uint8)
        filled, filled_rgb = fill_nearest(observed, values, colour)
        np.testing.assert_array_equal(filled[observed], values[observed])
        obs_rc = np.argwhere(observed)
        for r, c in np.argwhere(~observed):
            dist = np.hypot(obs_rc[:, 0] - r, obs_rc[:, 1] - c)
            sources = np.flatnonzero((values[observed] == filled[r, c]) & (colour[observed] == filled_rgb[r, c]).all(axis=1))
            assert sources.size and dist[sources].min() <= dist.min() + 0.5  # OpenCV's 5x5 chamfer is near-exact
    empty = np.zeros((4, 4), bool)
    np.testing.assert_array_equal(fill_nearest(empty, np.ones((4, 4)))[0], np.ones((4, 4)))


def test_plane_seen_obliquely_has_its_height_everywhere():
    rng = np.random.default_rng(3)
    plane_h = 0.05
    for _ in range(5):
        K, T = oblique_camera(rng)
        d = world_rays(K, T, 128, 128)
        depth = ((FLOOR_Z_M + plane_h - T[2, 3]) / d[:, 2]).reshape(128, 128).astype(np.float32)
        hm = heightmap_from_rgbd(depth, K, T, SPEC)
        assert hm.observed.mean() > 0.2
        np.testing.assert_allclose(hm.height_m[hm.observed], plane_h, atol=1e-5)
        np.testing.assert_allclose(hm.height_m, plane_h, atol=1e-5)  # filled from observed cells only
        assert hm.rgb is None


def box_cells(hm: Heightmap, box_height_m: float) -> np.ndarray:
    return hm.observed & (hm.height_m > box_height_m / 2)


def test_box_appears_at_its_true_place_and_height():
    rng = np.random.default_rng(4)
    for _ in range(5):
        K, T = oblique_camera(rng, size_px=256)
        centre = np.array([rng.uniform(-0.1, 0.1), rng.uniform(0.0, 0.1)])
        half = rng.uniform(0.02, 0.05, size=2)
        height = float(rng.uniform(0.03, 0.12))
        depth, rgb = render_box(K, T, 256, centre, half, height)
        hm = heightmap_from_rgbd(depth, K, T, SPEC, rgb=rgb)
        cells = box_cells(hm, height)
        vv, uu = np.nonzero(cells)
        xy = heightmap_uv_to_world_xy(np.stack([uu, vv], axis=1), SPEC)
        # Every high cell is the box (its centre within a cell diagonal of the footprint) ...
        assert np.all(np.abs(xy - centre) <= half + SPEC.cell_m * 0.71)
        # ... every cell wholly on the top face is seen at exactly the box height, in the box's colour ...
        (x0, x1), (y0, y1) = centre - half, centre + half
        all_xy = heightmap_uv_to_world_xy(np.stack(np.meshgrid(np.arange(SPEC.shape_hw[1]), np.arange(SPEC.shape_hw[0])),
                                                   axis=-1).reshape(-1, 2), SPEC).reshape(*SPEC.shape_hw, 2)
        top = ((np.abs(all_xy - centre) < half - SPEC.cell_m / 2).all(axis=-1)) & hm.observed
        assert top.sum() >= 0.6 * (4 * half[0] * half[1]) / SPEC.cell_m**2
        np.testing.assert_allclose(hm.height_m[top], height, atol=1e-5)
        assert np.all(hm.rgb[top] == (200, 30, 30))
        assert hm.height_m.max() == pytest.approx(height, abs=1e-5)
        # ... and the box's cells are centred on it.
        np.testing.assert_allclose(xy.mean(axis=0), centre, atol=SPEC.cell_m / 2)
        # The heightmap pixel at the box centre back to 3D is the centre of its top face.
        p = heightmap_point_world(world_to_heightmap_uv(centre, SPEC), hm)[0]
        np.testing.assert_allclose(p, [centre[0], centre[1], FLOOR_Z_M + height], atol=1e-5)


def test_heightmap_point_world():
    rng = np.random.default_rng(5)
    hh, ww = SPEC.shape_hw
    hm = Heightmap(height_m=rng.random((hh, ww)).astype(np.float32) * 0.2, rgb=None,
                   observed=np.ones((hh, ww), bool), spec=SPEC)
    uv = rng.uniform(-0.49, [ww - 0.51, hh - 0.51], size=(200, 2))
    p = heightmap_point_world(uv, hm)
    np.testing.assert_allclose(p[:, :2], heightmap_uv_to_world_xy(uv, SPEC))
    r, c = np.rint(uv[:, 1]).astype(int), np.rint(uv[:, 0]).astype(int)
    np.testing.assert_allclose(p[:, 2], FLOOR_Z_M + hm.height_m[r, c], atol=1e-7)
    outside = heightmap_point_world([[-0.6, 3.0], [3.0, hh - 0.5], [np.nan, 1.0]], hm)
    assert np.isnan(outside).all()


# -- augmentation ----------------------------------------------------------------


def test_rigid_transform_is_a_world_rotation_about_the_vertical():
    rng = np.random.default_rng(6)
    for _ in range(20):
        angle = float(rng.uniform(-math.pi, math.pi))
        centre_uv = rng.uniform(0, 100, size=2)
        shift = rng.uniform(-20, 20, size=2)
        A = rigid_transform_2d(angle, shift, centre_uv)
        expected = cv2.getRotationMatrix2D((float(centre_uv[0]), float(centre_uv[1])), math.degrees(angle), 1.0)
        expected[:, 2] += shift
        np.testing.assert_allclose(A, expected, atol=1e-4)  # OpenCV takes the centre as float32
        # Rotating world points by +angle about z through the centre, then shifting by (-dv, -du) cells.
        xy = rng.uniform(-0.3, 0.3, size=(50, 2))
        c_xy = heightmap_uv_to_world_xy(centre_uv, SPEC)[0]
        Rz = np.array([[math.cos(angle), -math.sin(angle)], [math.sin(angle), math.cos(angle)]])
        moved = (xy - c_xy) @ Rz.T + c_xy + np.array([-shift[1], -shift[0]]) * SPEC.cell_m
        np.testing.assert_allclose(transform_uv(world_to_heightmap_uv(xy, SPEC), A),
                                   world_to_heightmap_uv(moved, SPEC), atol=1e-9)


def test_augmentation_moves_labels_with_pixels():
    rng = np.random.default_rng(7)
    hh, ww = SPEC.shape_hw
    for _ in range(20):
        r, c = int(rng.integers(30, hh - 30)), int(rng.integers(30, ww - 30))
        height = np.zeros((hh, ww), np.float32)
        height[r - 1 : r + 2, c - 1 : c + 2] = 0.1  # a 3x3 blob: nearest sampling can't lose its centre
        rgb = np.zeros((hh, ww, 3), np.uint8)
        rgb[r, c] = 255
        observed = np.zeros((hh, ww), bool)
        observed[r, c] = True
        hm = Heightmap(height_m=height, rgb=rgb, observed=observed, spec=SPEC)
        while True:  # a random map that keeps the blob in the image
            A = rigid_transform_2d(float(rng.uniform(-math.pi, math.pi)), rng.uniform(-15, 15, size=2),
                                   rng.uniform(0, [ww, hh]))
            target = transform_uv([c, r], A)[0]
            if np.all((target > 3) & (target < np.array([ww, hh]) - 4)):
                break
        warped = warp_heightmap(hm, A)
        tc, tr = np.rint(target).astype(int)
        assert warped.height_m[tr, tc] == pytest.approx(0.1)
        vv, uu = np.nonzero(warped.height_m > 0)
        np.testing.assert_allclose([uu.mean(), vv.mean()], target, atol=0.75)
        assert warped.observed.dtype == bool and warped.observed.sum() <= 2
        # Linear interpolation: the single bright colour cell's weight centre lands on the label.
        lin = warp_heightmap(hm, A, interpolation="linear")
        w = lin.rgb[..., 0].astype(np.float64)
        vv, uu = np.mgrid[0:hh, 0:ww]
        np.testing.assert_allclose([(w * uu).sum() / w.sum(), (w * vv).sum() / w.sum()], target, atol=0.35)
        assert lin.height_m[0, 0] == 0.0  # border: floor


def test_rotating_the_world_rotates_the_heightmap():
    """A box yawed about its vertical axis, seen by the same camera, gives the warped heightmap."""
    rng = np.random.default_rng(8)
    for _ in range(3):
        K, T = oblique_camera(rng, size_px=256)
        centre = np.array([rng.uniform(-0.05, 0.05), rng.uniform(0.0, 0.1)])
        half, height = np.array([0.05, 0.02]), 0.04
        angle = float(rng.uniform(-math.pi, math.pi))
        hm0 = heightmap_from_rgbd(*render_box(K, T, 256, centre, half, height)[:1], K, T, SPEC)
        hm1 = heightmap_from_rgbd(*render_box(K, T, 256, centre, half, height, yaw_rad=angle)[:1], K, T, SPEC)
        A = rigid_transform_2d(angle, (0.0, 0.0), world_to_heightmap_uv(centre, SPEC)[0])
        warped = warp_heightmap(hm0, A)
        a, b = box_cells(warped, height), box_cells(hm1, height)
        assert (a & b).sum() / (a | b).sum() > 0.85


# -- the nut assembly scene --------------------------------------------------------


@pytest.fixture(scope="module")
def own_nut_scene():
    """A scene of our own: the moved-camera test writes to its model."""
    from hsim.scene import load

    from tests.conftest import NUT_SCENE

    return load(NUT_SCENE)


def test_moved_recalibrated_camera_gives_the_same_heightmap(own_nut_scene):
    import mujoco

    from hsim.world.render import CameraRenderer

    scene = own_nut_scene
    model, task = scene.model, scene.task
    data = mujoco.MjData(model)
    scene.reset(data, 0)
    spec = _nut_assembly_spec()
    name, size = task.camera.name, task.camera.width
    cid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, name)

    with CameraRenderer(model, name, size, size) as renderer:
        frame0 = renderer.frame(data)
        cam0 = scene.camera_model(data)
        hm0 = heightmap_from_rgbd(frame0.depth_m, cam0.K, cam0.T_world_cam, spec, rgb=frame0.rgb)

        # Move the camera 2 cm and turn it 2 degrees about an oblique axis; it becomes a fixed camera.
        saved = model.cam_mode[cid].copy(), model.cam_pos[cid].copy(), model.cam_quat[cid].copy()
        try:
            axis = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
            dq, turn = np.zeros(4), np.zeros(9)
            mujoco.mju_axisAngle2Quat(dq, axis, math.radians(2.0))
            mujoco.mju_quat2Mat(turn, dq)
            quat = np.zeros(4)
            mujoco.mju_mat2Quat(quat, (turn.reshape(3, 3) @ data.cam_xmat[cid].reshape(3, 3)).ravel())
            model.cam_mode[cid] = mujoco.mjtCamLight.mjCAMLIGHT_FIXED
            model.cam_pos[cid] = data.cam_xpos[cid] + np.array([0.012, -0.016, 0.0])  # the camera is in the world body
            model.cam_quat[cid] = quat
            mujoco.mj_forward(model, data)
            frame1 = renderer.frame(data)
            cam1 = scene.camera_model(data)  # recalibrated
        finally:
            model.cam_mode[cid], model.cam_pos[cid], model.cam_quat[cid] = saved
            mujoco.mj_forward(model, data)
    hm1 = heightmap_from_rgbd(frame1.depth_m, cam1.K, cam1.T_world_cam, spec, rgb=frame1.rgb)
    assert np.linalg.norm(cam1.T_world_cam[:3, 3] - cam0.T_world_cam[:3, 3]) == pytest.approx(0.02)

    # The raw images differ a lot ...
    depth_changed = float((np.abs(frame0.depth_m - frame1.depth_m) > 0.01).mean())
    rgb_diff = float(np.abs(frame0.rgb.astype(np.int16) - frame1.rgb).mean())
    assert depth_changed > 0.25 and rgb_diff > 8.0
    # ... the heightmaps hardly.
    both = hm0.observed & hm1.observed
    dh = np.abs(hm0.height_m - hm1.height_m)[both]
    on_objects = (np.maximum(hm0.height_m, hm1.height_m) > 0.004)[both]  # most cells are bare table (dh = 0)
    assert both.mean() > 0.4
    assert np.median(dh) < 0.002
    assert (dh > 0.005).mean() < 0.05
    assert np.median(dh[on_objects]) < 0.002  # the tops agree; the disagreement is at edges, a cell wide
    # The nuts: same cells, and at the true place (handle on the nut, centre in the hole).
    vv, uu = np.mgrid[0 : spec.shape_hw[0], 0 : spec.shape_hw[1]]
    ious = []
    for obj in task.objects:
        centre_uv = world_to_heightmap_uv(data.xpos[scene.body_id(obj.body)][:2], spec)[0]
        near = np.hypot(uu - centre_uv[0], vv - centre_uv[1]) < 0.1 / spec.cell_m
        masks = [near & (hm.height_m > 0.004) & (hm.height_m < 0.05) for hm in (hm0, hm1)]
        ious.append((masks[0] & masks[1]).sum() / (masks[0] | masks[1]).sum())
        for kp in task.keypoints:
            if kp.body != obj.body or kp.site is None:
                continue
            uv = world_to_heightmap_uv(data.site_xpos[scene.site_id(kp.site)][:2], spec)
            for hm in (hm0, hm1):
                if "handle" in kp.name:  # the handle's cell is the nut's top (2 cm above the table)
                    z = heightmap_point_world(uv, hm)[0, 2] - FLOOR_Z_M
                    assert 0.015 < z < 0.025, (kp.name, z)
                else:  # the hole is narrow and deep: some cell next to the centre sees the table through it
                    z = heightmap_point_world(uv + np.mgrid[-1:2, -1:2].reshape(2, -1).T, hm)[:, 2] - FLOOR_Z_M
                    assert z.min() < 0.003, (kp.name, z)
    assert min(ious) > 0.8

    # Observed-cell fractions at the task's resolution and at twice it.
    with CameraRenderer(model, name, 2 * size, 2 * size) as renderer:
        frame2 = renderer.frame(data)
    cam2 = scene.camera_model(data, width_px=2 * size, height_px=2 * size)
    hm2 = heightmap_from_rgbd(frame2.depth_m, cam2.K, cam2.T_world_cam, spec)
    print(f"\nheightmap {spec.shape_hw} at {spec.cell_m * 1000:.0f} mm: observed {hm0.observed_fraction:.3f} of cells "
          f"at {size}x{size}, {hm2.observed_fraction:.3f} at {2 * size}x{2 * size}; moved camera: "
          f"observed in both {both.mean():.3f}, median |dh| {np.median(dh) * 1000:.2f} mm, "
          f"p99 {np.percentile(dh, 99) * 1000:.1f} mm, {100 * (dh > 0.005).mean():.1f} % > 5 mm; "
          f"on objects ({on_objects.sum()} cells) median {np.median(dh[on_objects]) * 1000:.2f} mm, "
          f"{100 * (dh[on_objects] > 0.005).mean():.1f} % > 5 mm; "
          f"nut IoU {min(ious):.3f}; raw depth changed > 1 cm at {100 * depth_changed:.0f} % of pixels, "
          f"mean |drgb| {rgb_diff:.1f}")
    assert hm2.observed_fraction > hm0.observed_fraction
