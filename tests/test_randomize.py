"""Scene randomisation: the spec's validation, the sample's determinism and ranges, and that
applying a sample changes what the camera sees and nothing the physics computes."""

from __future__ import annotations

import copy
import json
import math
import pickle
from pathlib import Path

import mujoco
import numpy as np
import pytest

from hsim.world import randomize as rz
from hsim.world.render import CameraRenderer
from hsim.scene import Scene, load_spec
from hsim.world.task import load_task, task_path_for

from .conftest import NUT_SCENE

VARIANTS_FILE = NUT_SCENE.with_suffix("").with_suffix(".variants.json")
TASK = load_task(task_path_for(NUT_SCENE))
CAMERA = TASK.camera.name
TABLE_GEOMS = ["table_visual"]  # the MJCF names this file uses, in one place
FLOOR_GEOMS = ["floor"]
WALL_GEOMS = ["wall_*_visual"]
KEEP_CLEAR = [o.body for o in TASK.objects] + [t for _o, t in TASK.success.pairs]
TABLE_TOP_Z_M = TASK.table_top_z_m

# The full envelope of changes, at its extremes where that makes the test stronger.
RICH = {
    "light": {"lights": [0], "headlight": True, "intensity_scale": [0.3, 1.5],
              "tint_rgb": [[0.8, 0.8, 0.8], [1.0, 1.0, 1.0]], "elevation_deg": [0, 90], "azimuth_deg": [-180, 180],
              "extra": {"count": [1, 1], "diffuse": [0.1, 0.5], "specular": [0, 0.3],
                        "elevation_deg": [0, 90], "azimuth_deg": [-180, 180]}},
    "surfaces": {
        "table": {"geoms": TABLE_GEOMS, "albedo": [0.05, 0.9], "tint_rgb": [[0.5, 0.5, 0.5], [1, 1, 1]],
                  "textures": ["textures/light-wood.png", "textures/dark-wood.png"]},
        "floor": {"geoms": FLOOR_GEOMS, "albedo": [0.05, 0.9], "textures": ["original", "textures/wood-tiles.png"]},
        "walls": {"geoms": WALL_GEOMS, "albedo": [0.05, 0.9], "textures": ["plain", "textures/white-bricks.png"]},
    },
    "camera": {"name": CAMERA, "translation_m": [0.0, 0.03], "rotation_deg": [0.0, 3.0]},
    "clutter": {"count": [3, 3], "size_m": [0.02, 0.08], "region_xy_m": [[-0.35, -0.35], [0.35, 0.35]],
                "surface_z_m": TABLE_TOP_Z_M, "clearance_m": 0.12, "keep_clear_of": KEEP_CLEAR},
}
RICH_SPEC = rz.randomization_from_dict(RICH)


def _compile(randomization: rz.RandomizationSpec | None):
    spec = load_spec(NUT_SCENE)
    handles = rz.prepare_spec(spec, randomization) if randomization is not None else None
    model = spec.compile()
    return Scene(NUT_SCENE, model, TASK), handles


@pytest.fixture(scope="module")
def rich():
    scene, handles = _compile(RICH_SPEC)
    return scene, handles


def _random_xy(seed: int) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    return {n: rng.uniform(-0.25, 0.25, size=2) for n in KEEP_CLEAR}


# -- the sample --------------------------------------------------------------------------------


def test_sample_is_deterministic_per_seed_and_differs_between_seeds() -> None:
    xy = _random_xy(0)
    first = [rz.sample(RICH_SPEC, s, xy).as_dict() for s in range(12)]
    assert first == [rz.sample(RICH_SPEC, s, xy).as_dict() for s in range(12)]
    dumped = [json.dumps(d, sort_keys=True) for d in first]
    assert len(set(dumped)) == len(dumped)
    for kind in ("light", "surfaces", "camera", "clutter"):
        assert len({json.dumps(d[kind], sort_keys=True) for d in first}) == len(first), kind


def test_each_kind_draws_from_its_own_stream() -> None:
    """Dropping one kind from a spec does not change what the others draw."""
    xy = _random_xy(1)
    full = rz.sample(RICH_SPEC, 5, xy)
    for kind in ("light", "surfaces", "camera", "clutter"):
        others = rz.randomization_from_dict({k: v for k, v in RICH.items() if k != kind})
        part = rz.sample(others, 5, xy)
        for k in ("light", "surfaces", "camera", "clutter"):
            assert getattr(part, k) == (None if k == kind else getattr(full, k))


def test_sample_stays_inside_the_spec_ranges() -> None:
    for seed in range(60):
        xy = _random_xy(seed)
        s = rz.sample(RICH_SPEC, seed, xy)
        lt = s.light
        assert 0.3 <= lt.intensity_scale <= 1.5 and all(0.8 <= c <= 1.0 for c in lt.tint_rgb)
        for d in [*lt.dirs_world, *(e.dir_world for e in lt.extra)]:
            assert abs(np.linalg.norm(d) - 1.0) < 1e-12 and d[2] <= 0.0  # shines down: from the upper hemisphere
        assert len(lt.extra) == 1 and 0.1 <= lt.extra[0].diffuse_rgb[0] <= 0.5
        for sf in s.surfaces:
            assert sf.texture in RICH["surfaces"][sf.group]["textures"]
            assert all(0.05 * 0.5 - 1e-12 <= c <= 0.9 + 1e-12 for c in sf.rgb_scale)
        assert 0.0 <= s.camera.distance_m <= 0.03 + 1e-12 and 0.0 <= s.camera.angle_deg <= 3.0 + 1e-9
        assert len(s.clutter) <= 3
        for i, o in enumerate(s.clutter):
            full = 2 * np.array(o.size)[: {"box": 3, "cylinder": 2, "sphere": 1}[o.shape]]
            assert np.all((0.02 - 1e-12 <= full) & (full <= 0.08 + 1e-12))
            assert -0.35 <= o.pos_m[0] - o.footprint_radius_m and o.pos_m[0] + o.footprint_radius_m <= 0.35
            assert -0.35 <= o.pos_m[1] - o.footprint_radius_m and o.pos_m[1] + o.footprint_radius_m <= 0.35
            for p in xy.values():
                assert math.hypot(o.pos_m[0] - p[0], o.pos_m[1] - p[1]) - o.footprint_radius_m >= 0.12
            for other in s.clutter[:i]:
                gap = math.hypot(o.pos_m[0] - other.pos_m[0], o.pos_m[1] - other.pos_m[1])
                assert gap >= o.footprint_radius_m + other.footprint_radius_m


def test_sample_is_json_and_needs_the_clearance_bodies() -> None:
    s = rz.sample(RICH_SPEC, 3, _random_xy(3))
    assert json.loads(json.dumps(s.as_dict())) == s.as_dict()
    with pytest.raises(rz.InvalidRandomization, match="xy positions were not given"):
        rz.sample(RICH_SPEC, 3)
    with pytest.raises(rz.InvalidRandomization, match="non-negative integer"):
        rz.sample(RICH_SPEC, -1, _random_xy(3))


# -- validation --------------------------------------------------------------------------------

BAD = [  # (path into RICH, bad value, what the message must say)
    (("light", "intensity_scale"), [1.5, 0.3], "min > max"),
    (("light", "intensity_scale"), [0.3, float("nan")], "finite"),
    (("light", "intensity_scale"), [0.3, float("inf")], "finite"),
    (("light", "intensity_scale"), [-0.1, 1.0], "outside"),
    (("light", "intensity_scale"), 1.0, "[min, max]"),
    (("light", "intensity_scale"), ["0.3", 1.0], "expected a number"),
    (("light", "tint_rgb"), [[0.8, 0.8], [1, 1]], "[[r, g, b] min"),
    (("light", "tint_rgb"), [[0.8, 0.8, 0.8], [1, 1, 1.2]], "outside [0, 1]"),
    (("light", "elevation_deg"), [-10, 90], "outside"),
    (("light", "azimuth_deg"), [-180, 400], "more than 360"),
    (("light", "headlight"), 1, "true or false"),
    (("light", "lights"), [0, 0], "twice"),
    (("light", "lights"), [-1], "negative"),
    (("light", "colour"), [1, 1], "unknown field 'colour'"),
    (("light", "extra", "count"), [0, 1.5], "integer range"),
    (("light", "extra", "count"), [0, 9], "outside"),
    (("surfaces", "table", "albedo"), [0.05, 1.2], "outside"),
    (("surfaces", "table", "geoms"), [], "non-empty list"),
    (("surfaces", "table", "textures"), ["wood"], "neither"),
    (("surfaces", "table", "texrepeat"), [0, 1], "positive"),
    (("camera", "translation_m"), [0.0, -0.01], "min > max"),
    (("camera", "rotation_deg"), [0.0, 90.0], "outside"),
    (("camera", "name"), "", "camera name"),
    (("clutter", "count"), [True, 3], "integer range"),
    (("clutter", "shapes"), ["cone"], "unknown shape 'cone'"),
    (("clutter", "size_m"), [0.0, 0.08], "outside"),
    (("clutter", "clearance_m"), -0.1, ">= 0"),
    (("clutter", "clearance_m"), float("nan"), "finite"),
    (("clutter", "region_xy_m"), [[0.3, 0.0], [-0.3, 0.1]], "min > max"),
    (("clutter", "surface_z_m"), None, "expected a number"),
    (("layout",), {"widen_x_m": [0, 2.0]}, "outside"),
    ((), {"lighting": {}}, "unknown field 'lighting'"),
]


@pytest.mark.parametrize(("path", "value", "message"), BAD, ids=[".".join(p[0]) + f"={p[1]!r}" for p in BAD])
def test_bad_spec_is_rejected_with_the_field_and_value(path, value, message) -> None:
    raw = copy.deepcopy(RICH)
    if not path:
        raw.update(value)
    else:
        node = raw
        for key in path[:-1]:
            node = node[key]
        node[path[-1]] = value
    with pytest.raises(rz.InvalidRandomization) as info:
        rz.randomization_from_dict(raw, "spec.json")
    text = str(info.value)
    assert "\n" not in text and message in text
    unknown_key = message.startswith("unknown field")  # then the message names the key, not a value
    assert text.startswith(".".join(["spec.json", *(path[:-1] if unknown_key else path)]))  # names the field
    leaves = value.values() if isinstance(value, dict) else value if isinstance(value, list) else ()
    assert unknown_key or any(repr(v) in text for v in [value, *leaves])  # and the bad value
    assert isinstance(info.value, rz.InvalidTask)


def test_missing_required_fields_are_named() -> None:
    for raw, field in [({"light": {}}, "'lights'"), ({"camera": {}}, "'name'"),
                       ({"clutter": {"count": [0, 1]}}, "'size_m'"),
                       ({"surfaces": {"table": {}}}, "'geoms'"),
                       ({"light": {"lights": [0], "elevation_deg": [0, 90]}}, "both elevation_deg and azimuth_deg")]:
        with pytest.raises(rz.InvalidRandomization, match=field):
            rz.randomization_from_dict(raw)


def test_shipped_variants_load_and_cover_every_kind() -> None:
    variants = rz.load_variants(VARIANTS_FILE)
    kinds = ("light", "surfaces", "camera", "clutter", "layout")
    for kind in kinds:
        assert any(getattr(v, kind) is not None for v in variants.values()), kind
    assert all(getattr(variants["combined"], k) is not None for k in kinds)
    with pytest.raises(rz.InvalidRandomization, match="known: .*combined"):
        rz.variant(variants, "no_such_variant")
    spec = load_spec(NUT_SCENE)  # every name and texture they use is in the scene
    for v in variants.values():
        rz.prepare_spec(spec.copy(), v)


def test_bad_variants_files_are_rejected(tmp_path: Path) -> None:
    cases = [("{", "not valid JSON (line 1"), ('{"variant": {}}', "unknown field 'variant'"),
             ('{"variants": {}}', "expected an object of named specs"),
             ('{"variants": {"a b": {}}}', "variant name 'a b'"),
             ('{"variants": {"dark": {"light": {"lights": [0], "intensity_scale": [2, 1]}}}}',
              "variants.dark.light.intensity_scale: range [2, 1] has min > max")]
    for i, (text, message) in enumerate(cases):
        path = tmp_path / f"v{i}.json"
        path.write_text(text)
        with pytest.raises(rz.InvalidRandomization, match=message.replace("[", r"\[").replace("(", r"\(")):
            rz.load_variants(path)
    with pytest.raises(rz.InvalidRandomization, match="does not exist"):
        rz.load_variants(tmp_path / "missing.json")


def test_prepare_spec_checks_the_scene_names() -> None:
    cases = [({"light": {"lights": ["sun"]}}, "no light named 'sun'"),
             ({"light": {"lights": [3]}}, "no light id 3"),
             ({"surfaces": {"t": {"geoms": ["tabel_*"]}}}, "'tabel_\\*' matches no geom"),
             ({"surfaces": {"t": {"geoms": TABLE_GEOMS, "textures": ["textures/nope.png"]}}}, "nope.png' is not a file"),
             ({"surfaces": {"a": {"geoms": WALL_GEOMS}, "b": {"geoms": ["wall_left*"]}}}, "in group 'a' too"),
             ({"camera": {"name": "eye"}}, "no camera 'eye'"),
             ({"clutter": {**RICH["clutter"], "keep_clear_of": ["ghost"]}}, "no body 'ghost'")]
    for raw, message in cases:
        with pytest.raises(rz.InvalidRandomization, match=message):
            rz.prepare_spec(load_spec(NUT_SCENE), rz.randomization_from_dict(raw))
    spec = load_spec(NUT_SCENE)
    rz.prepare_spec(spec, RICH_SPEC)
    with pytest.raises(rz.InvalidRandomization, match="prepared .* already"):
        rz.prepare_spec(spec, RICH_SPEC)


def test_prepare_spec_adds_nothing_for_an_empty_spec_and_keeps_ids() -> None:
    base, _ = _compile(None)
    empty, _ = _compile(rz.RandomizationSpec())
    rich, _ = _compile(RICH_SPEC)
    for n in ("nbody", "ngeom", "nlight", "nmat", "ntex", "ncam", "nq", "nv", "nu"):
        assert getattr(empty.model, n) == getattr(base.model, n), n
    for n in ("nq", "nv", "nu", "ncam", "njnt", "nsensor"):
        assert getattr(rich.model, n) == getattr(base.model, n), n
    for obj, count in [(mujoco.mjtObj.mjOBJ_BODY, base.model.nbody), (mujoco.mjtObj.mjOBJ_GEOM, base.model.ngeom),
                       (mujoco.mjtObj.mjOBJ_LIGHT, base.model.nlight), (mujoco.mjtObj.mjOBJ_MATERIAL, base.model.nmat)]:
        for i in range(count):  # every existing element keeps its id
            assert mujoco.mj_id2name(rich.model, obj, i) == mujoco.mj_id2name(base.model, obj, i)
    assert rich.model.stat.extent == base.model.stat.extent and rich.model.stat.meaninertia == base.model.stat.meaninertia


# -- physics ----------------------------------------------------------------------------------


def test_physics_is_bit_identical_with_a_rich_sample_applied(rich) -> None:
    scene, handles = rich
    base, _ = _compile(None)
    d_rand, d_base = mujoco.MjData(scene.model), mujoco.MjData(base.model)
    seed = 11
    drawn, _ = rz.reset_randomized(scene, d_rand, handles, RICH_SPEC, seed)
    assert drawn.clutter and drawn.light.extra and drawn.camera.distance_m > 0  # it did change things
    base.reset(d_base, seed)
    rng = np.random.default_rng(seed)
    steps = int(round(1.0 / base.model.opt.timestep))
    for i in range(steps):
        u = rng.uniform(-1.0, 1.0, base.model.nu) * np.where(np.arange(base.model.nu) < 7, 8.0, 1.0)
        d_rand.ctrl[:] = u
        d_base.ctrl[:] = u
        if i == steps // 2:  # a new appearance mid-episode does not disturb the motion either
            rz.apply(scene.model, d_rand, handles, rz.sample(RICH_SPEC, seed + 1, _random_xy(seed)))
        mujoco.mj_step(scene.model, d_rand)
        mujoco.mj_step(base.model, d_base)
    robot = np.concatenate([scene.arm_qpos_adr, [scene.joint_qpos_adr(j) for j in TASK.robot.gripper_joints]])
    objects = np.concatenate([np.arange(a, a + 7) for a in (scene.joint_qpos_adr(o.joint) for o in TASK.objects)])
    assert np.abs(d_base.qpos[scene.arm_qpos_adr] - TASK.robot.init_qpos).max() > 0.05  # the arm moved
    np.testing.assert_array_equal(d_rand.qpos[robot], d_base.qpos[robot])
    np.testing.assert_array_equal(d_rand.qpos[objects], d_base.qpos[objects])
    np.testing.assert_array_equal(d_rand.qvel, d_base.qvel)
    rz.restore(scene.model, d_rand, handles)


def test_layout_widens_the_placement_ranges_only() -> None:
    wide = rz.randomization_from_dict({"layout": {"widen_x_m": [0.05, 0.05], "widen_y_m": [0.0, 0.05]}})
    layout = rz.sample_layout(wide, 4)
    assert layout.widen_x_m == 0.05 and 0.0 <= layout.widen_y_m <= 0.05
    task = rz.widened_task(TASK, layout)
    for o, w in zip(TASK.objects, task.objects):
        assert w.placement.x_range_m == (o.placement.x_range_m[0] - 0.05, o.placement.x_range_m[1] + 0.05)
        wy = layout.widen_y_m
        assert w.placement.y_range_m == (o.placement.y_range_m[0] - wy, o.placement.y_range_m[1] + wy)
        assert w.placement.yaw_range_rad == o.placement.yaw_range_rad and w.body == o.body
    assert rz.widened_task(TASK, None) is TASK
    scene = Scene(NUT_SCENE, mujoco.MjModel.from_xml_string("<mujoco/>"), task)
    xs = [scene.sample_placements(s)[o.name][0][0] for s in range(30) for o in TASK.objects]
    assert min(xs) < TASK.objects[0].placement.x_range_m[0] - 0.01  # some placements use the widened range
    with pytest.raises(rz.InvalidRandomization, match="object 'Bolt'"):
        rz.widened_task(TASK, rz.LayoutSample(objects=("Bolt",), widen_x_m=0.0, widen_y_m=0.0))


# -- rendering and the model's values ------------------------------------------------------------

_FIELDS = ("light_diffuse", "light_ambient", "light_specular", "light_dir", "light_pos", "light_active",
           "geom_rgba", "geom_matid", "geom_size", "geom_rbound", "geom_aabb", "body_pos", "body_quat",
           "cam_mode", "cam_pos", "cam_quat", "mat_rgba")


def _snapshot(model: mujoco.MjModel) -> dict[str, np.ndarray]:
    hl = model.vis.headlight
    out = {f: getattr(model, f).copy() for f in _FIELDS}
    out.update(hl_ambient=np.array(hl.ambient), hl_diffuse=np.array(hl.diffuse), hl_specular=np.array(hl.specular))
    return out


def test_apply_then_restore_gives_the_original_values_and_apply_is_idempotent(rich) -> None:
    scene, handles = rich
    m = scene.model
    d = mujoco.MjData(m)
    rz.restore(m, d, handles)
    before = _snapshot(m)
    s1, _ = rz.reset_randomized(scene, d, handles, RICH_SPEC, 21)
    once = _snapshot(m)
    changed = [k for k in before if not np.array_equal(before[k], once[k])]
    assert {"light_diffuse", "light_dir", "light_active", "geom_rgba", "body_pos", "cam_pos", "cam_mode",
            "hl_diffuse"} <= set(changed)
    rz.apply(m, d, handles, rz.sample(RICH_SPEC, 22, _random_xy(0)))
    rz.apply(m, d, handles, s1)
    rz.apply(m, d, handles, s1)
    assert all(np.array_equal(once[k], v) for k, v in _snapshot(m).items())
    rz.restore(m, d, handles)
    after = _snapshot(m)
    for k in before:
        np.testing.assert_array_equal(after[k], before[k], err_msg=k)
    clone = pickle.loads(pickle.dumps(handles))  # handles travel to worker processes without the snapshot
    assert clone == handles and not clone._defaults


def test_moved_camera_stays_within_its_bounds(rich) -> None:
    scene, handles = rich
    m = scene.model
    d = mujoco.MjData(m)
    cid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_CAMERA, CAMERA)
    exact = rz.randomization_from_dict({"camera": {"name": CAMERA, "translation_m": [0.03, 0.03],
                                                   "rotation_deg": [3.0, 3.0]}})
    for seed, spec in [(s, RICH_SPEC) for s in range(5)] + [(7, exact)]:
        rz.restore(m, d, handles)
        scene.reset(d, seed)
        p0, R0 = d.cam_xpos[cid].copy(), d.cam_xmat[cid].reshape(3, 3).copy()
        drawn = rz.sample(spec, seed, {n: d.xpos[scene.body_id(n)][:2] for n in KEEP_CLEAR})
        rz.apply(m, d, handles, drawn)
        moved = float(np.linalg.norm(d.cam_xpos[cid] - p0))
        turned = math.degrees(math.acos(np.clip((np.trace(R0.T @ d.cam_xmat[cid].reshape(3, 3)) - 1) / 2, -1, 1)))
        assert moved <= 0.03 + 1e-9 and turned <= 3.0 + 1e-6
        assert moved == pytest.approx(drawn.camera.distance_m, abs=1e-9)
        assert turned == pytest.approx(drawn.camera.angle_deg, abs=1e-4)
        assert m.cam_mode[cid] == mujoco.mjtCamLight.mjCAMLIGHT_FIXED
        assert scene.camera_model(d).T_world_cam[:3, 3] == pytest.approx(d.cam_xpos[cid])  # perception sees the new pose
    rz.restore(m, d, handles)


def test_clutter_after_reset_keeps_clear_of_the_nuts_and_pegs(rich) -> None:
    scene, handles = rich
    m = scene.model
    d = mujoco.MjData(m)
    for seed in range(6):
        drawn, _ = rz.reset_randomized(scene, d, handles, RICH_SPEC, seed)
        names = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b) for b in range(m.nbody)]
        shown = [b for b, n in enumerate(names) if n.startswith(rz.PREFIX + "clutter") and d.xpos[b][2] > 0]
        assert len(shown) == len(drawn.clutter)
        for b in shown:
            g = int(m.body_geomadr[b])
            assert m.geom_contype[g] == 0 and m.geom_conaffinity[g] == 0 and m.body_mass[b] == 0
            bottom = d.xpos[b][2] - {2: m.geom_size[g][0], 5: m.geom_size[g][1], 6: m.geom_size[g][2]}[int(m.geom_type[g])]
            assert bottom == pytest.approx(TABLE_TOP_Z_M)
            r = next(o.footprint_radius_m for o in drawn.clutter if np.allclose(o.pos_m, d.xpos[b]))
            for n in KEEP_CLEAR:
                p = d.xpos[scene.body_id(n)]
                assert math.hypot(*(d.xpos[b][:2] - p[:2])) - r >= 0.12
    rz.restore(m, d, handles)


def test_rendered_frame_changes_under_the_sample_and_comes_back(rich) -> None:
    scene, handles = rich
    m = scene.model
    d = mujoco.MjData(m)
    rz.restore(m, d, handles)
    scene.reset(d, 3)
    xy = {n: d.xpos[scene.body_id(n)][:2] for n in KEEP_CLEAR}
    drawn = rz.sample(RICH_SPEC, 3, xy)
    table = rz.randomization_from_dict({"surfaces": {"table": RICH["surfaces"]["table"]}})
    light = rz.randomization_from_dict({"light": {k: v for k, v in RICH["light"].items() if k != "extra"}})
    with CameraRenderer(m, CAMERA, TASK.camera.width, TASK.camera.height) as cam:
        rgb0, depth0, seg0 = cam.rgb(d), cam.depth_m(d), cam.segmentation_body(d)
        table_px = np.isin(seg0, [scene.body_id(TASK.table_body)])
        assert table_px.mean() > 0.3
        rz.apply(m, d, handles, rz.sample(light, 3))
        assert np.abs(cam.rgb(d).astype(int) - rgb0).mean() > 2.0
        np.testing.assert_array_equal(cam.depth_m(d), depth0)  # light changes no geometry
        rz.apply(m, d, handles, rz.sample(table, 3))
        rgb_t = cam.rgb(d)
        assert np.abs(rgb_t.astype(int) - rgb0)[table_px].mean() > 10.0
        only_clutter = rz.AppearanceSample(seed=3, clutter=drawn.clutter)
        rz.apply(m, d, handles, only_clutter)
        depth_c, seg_c = cam.depth_m(d), cam.segmentation_body(d)
        clutter_ids = [i for i in range(m.nbody)
                       if mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, i).startswith(rz.PREFIX + "clutter")]
        seen = np.isin(seg_c, clutter_ids)
        assert seen.sum() > 10  # the clutter is in view, nearer than the table it stands on
        assert np.all(depth_c[seen] < depth0[seen])
        np.testing.assert_array_equal(depth_c[~seen], depth0[~seen])
        rz.restore(m, d, handles)
        np.testing.assert_array_equal(cam.rgb(d), rgb0)
        np.testing.assert_array_equal(cam.depth_m(d), depth0)


def test_original_texture_at_full_albedo_looks_unchanged_and_specular_darkens() -> None:
    """"original" draws on the group's copy of the scene's material: the same picture."""
    groups = {"table": {"geoms": TABLE_GEOMS, "textures": ["original"]}, "floor": {"geoms": FLOOR_GEOMS},
              "walls": {"geoms": WALL_GEOMS}}
    same = rz.randomization_from_dict({"surfaces": groups})
    dark = rz.randomization_from_dict({"surfaces": {"table": {"geoms": TABLE_GEOMS, "albedo": [0.05, 0.05]}}})
    matte = rz.randomization_from_dict({"surfaces": {"table": {"geoms": TABLE_GEOMS, "albedo": [0.05, 0.05],
                                                               "specular": [0.0, 0.0]}}})
    scene, handles = _compile(rz.randomization_from_dict({"surfaces": {**groups, "table": {
        "geoms": TABLE_GEOMS, "textures": ["original"], "specular": [0.0, 0.0]}}}))
    m = scene.model
    d = mujoco.MjData(m)
    scene.reset(d, 2)
    with CameraRenderer(m, CAMERA, TASK.camera.width, TASK.camera.height) as cam:
        table_px = cam.segmentation_body(d) == scene.body_id(TASK.table_body)
        rgb0 = cam.rgb(d)
        drawn = rz.sample(same, 2)
        rz.apply(m, d, handles, drawn)
        assert m.geom_matid[m.geom(TABLE_GEOMS[0]).id] != rz._defaults(m, handles).geom_matid["table"][0]
        np.testing.assert_array_equal(cam.rgb(d), rgb0)
        rz.apply(m, d, handles, rz.sample(dark, 2))
        rgb_dark = cam.rgb(d)
        rz.apply(m, d, handles, rz.sample(matte, 2))
        rgb_matte = cam.rgb(d)
        scene_mat = m.mat_specular[rz._defaults(m, handles).geom_matid["table"][0]]
        assert scene_mat > 0  # the scene's own material is untouched
    assert rgb0[table_px].mean() > 200
    assert rgb_matte[table_px].mean() < rgb_dark[table_px].mean() - 10 and rgb_matte[table_px].mean() < 40
