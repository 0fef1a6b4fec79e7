"""Perception views: labels in view pixels, the way back to camera pixels, augmentation that moves labels."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from perception.geometry.heightmap import HeightmapSpec
from perception.learning.task_training import augment_batch
from perception.geometry.views import ViewError, ViewSpec, in_view, render_view, view_to_camera_uv, world_to_view_uv

from .conftest import NUT_SCENE


@pytest.fixture(scope="module")
def frame():
    from hsim.world.render import CameraRenderer
    from hsim.scene import load
    from hsim.world.truth import keypoints_world

    scene = load(NUT_SCENE)
    data = mujoco.MjData(scene.model)
    scene.reset(data, 3)
    t = scene.task
    with CameraRenderer(scene.model, t.camera.name, t.camera.width, t.camera.height) as r:
        rgb, depth = r.rgb(data), r.depth_m(data)
    return scene, rgb, depth, scene.camera_model(data), keypoints_world(scene.model, data, t)


def test_heightmap_view_keypoints_round_trip_to_camera_pixels(frame) -> None:
    """A keypoint's heightmap label, mapped back through the heightmap and the camera, lands on its camera pixel."""
    scene, rgb, depth, cam, kp = frame
    task = scene.task
    view = ViewSpec("heightmap", ("height", "rgb"), task.camera.heightmap)
    v = render_view(view, rgb, depth, cam)
    assert v.image.shape == (*task.camera.heightmap.shape_hw, 4) and v.image.dtype == np.uint8
    uv = world_to_view_uv(view, kp, cam)
    # the handle keypoints lie 1 cm under the nut's top face; give the way back the plane of the truth
    back = view_to_camera_uv(view, uv, v, cam, kp[:, 2])
    np.testing.assert_allclose(back, cam.project(kp)[0], atol=1e-6)
    # with the heightmap's own heights, a handle's pixel is the nut's top above it: within a pixel in the camera
    h = task.keypoint_index("SquareNut_handle")
    top = view_to_camera_uv(view, uv[[h]], v, cam, np.array([np.nan]))
    assert np.linalg.norm(top[0] - cam.project(kp[[h]])[0][0]) < 1.5
    # the nut's top is about 2 cm above the table in the height channel (0..max_height_m -> 0..255)
    c, r = np.rint(uv[h]).astype(int)
    assert 0.012 < v.image[r, c, 0] / 255 * task.camera.heightmap.max_height_m < 0.03


def test_camera_rgb_view_is_the_frame(frame) -> None:
    scene, rgb, depth, cam, kp = frame
    view = ViewSpec()
    assert view.is_camera_rgb and view.num_channels == 3
    np.testing.assert_array_equal(render_view(view, rgb, depth, cam).image, rgb)
    np.testing.assert_allclose(world_to_view_uv(view, kp, cam), cam.project(kp)[0])
    d = render_view(ViewSpec("camera", ("rgb", "depth")), rgb, depth, cam).image
    assert d.shape == (*rgb.shape[:2], 4) and d[..., 3].std() > 5


@pytest.mark.parametrize("kwargs", [{"kind": "top"}, {"kind": "camera", "channels": ("height",)},
                                    {"kind": "heightmap", "channels": ("height",)},
                                    {"kind": "camera", "channels": ()}, {"kind": "camera", "channels": ("rgb", "rgb")}])
def test_bad_views_are_refused(kwargs) -> None:
    with pytest.raises(ViewError):
        ViewSpec(**kwargs)


def test_view_spec_round_trips_through_its_dict() -> None:
    hm = HeightmapSpec((-0.2, 0.2), (-0.3, 0.3), 0.005, 0.8)
    for v in (ViewSpec(), ViewSpec("heightmap", ("height",), hm), ViewSpec("camera", ("depth",))):
        assert ViewSpec.from_dict(v.as_dict()) == v
    assert ViewSpec.from_dict(None) == ViewSpec()  # checkpoints from before views


def test_a_point_above_the_ceiling_or_off_the_grid_is_not_in_the_heightmap() -> None:
    hm = HeightmapSpec((-0.2, 0.2), (-0.3, 0.3), 0.005, 0.8, ceiling_m=0.16)
    spec = ViewSpec("heightmap", ("height",), hm)
    world = np.array([[0.0, 0.0, 0.85],     # a nut on the table
                      [0.0, 0.0, 0.99],     # lifted 19 cm: above the ceiling
                      [0.5, 0.0, 0.85],     # beyond the grid in x
                      [np.nan, 0.0, 0.85]])
    uv = world_to_view_uv(spec, world, None)
    assert in_view(spec, world, uv, (128, 128)).tolist() == [True, False, False, False]
    # a camera view has no ceiling: only the image's bounds count
    cam = ViewSpec()
    assert in_view(cam, world, np.array([[5.0, 5.0], [5.0, 5.0], [130.0, 5.0], [np.nan, 1.0]]), (128, 128)).tolist() \
        == [True, True, False, False]


def _dots(n: int, h: int, w: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Images with one bright 3x3 dot per keypoint (channel j carries keypoint j)."""
    kps = rng.uniform(20, [w - 21, h - 21], (n, 2, 2)).round()
    img = np.zeros((n, h, w, 2), np.uint8)
    for i in range(n):
        for j in range(2):
            u, v = kps[i, j].astype(int)
            img[i, v - 1:v + 2, u - 1:u + 2, j] = 255
    return img, kps.astype(np.float32)


@pytest.mark.parametrize("kind", ["heightmap", "camera"])
def test_augmentation_moves_labels_with_pixels(kind) -> None:
    rng = np.random.default_rng(0)
    hm = HeightmapSpec((-0.28, 0.28), (-0.36, 0.36), 0.005, 0.8)
    view = ViewSpec(kind, ("height",) if kind == "heightmap" else ("depth",), hm)
    img, kps = _dots(12, 112, 144, rng)
    vis = np.ones((12, 2), bool)
    out, kp2, vis2 = augment_batch(img, kps, vis, rng, view, max_shift_px=10)
    assert out.shape == img.shape and (kp2 != kps).any()
    for i in range(12):
        for j in range(2):
            if not vis2[i, j]:
                continue
            ys, xs = np.nonzero(out[i, ..., j] > 0)
            assert len(xs), (i, j)
            centre = np.array([xs.mean(), ys.mean()])
            assert np.linalg.norm(centre - kp2[i, j]) < 1.0, (kind, i, j, centre, kp2[i, j])
