"""robosuite's single-arm tasks beyond nut assembly through the loop (PickPlaceCan, PickPlaceBread, Stack): one
table of what each task's scene and rule must be, the same checks for each, and each rule's own truth table.

A new task of this kind is a row of ``TASKS`` (its scene, robosuite's placement ranges, edits its rule must
refuse) and, where its rule is new, a truth table of hand-placed states below.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np
import pytest

from hsim.actions.pick_upright import FINGER_CLEAR_M, clear_closing_turn_rad, fingertip_clearance_m
from hsim.errors import InvalidTask
from hsim.loop import RunConfig, run_episodes
from hsim.world.placement import sample_placement
from hsim.scene import load, load_spec
from hsim.success.base import WorldPoints
from hsim.world.truth import keypoint_pos_world, object_states, task_success

from .conftest import REPO, scene_with_task_edit

CAN = REPO / "scenes" / "pick_place_can.xml"
BREAD = REPO / "scenes" / "pick_place_bread.xml"
STACK = REPO / "scenes" / "stack.xml"
PADS = ("gripper0_right_finger_joint1_tip", "gripper0_right_finger_joint2_tip")
ON_B = ("cubeA_main", "cubeB_main")
PAD1, PAD2 = (("cubeA_main", PADS[0]), ("cubeA_main", PADS[1]))


@dataclass(frozen=True)
class RobosuiteTask:
    """What one task's scene must be, as robosuite defines the task.

    Attributes:
        scene: the MJCF.
        primitives: its sub-tasks' primitives, in order.
        ranges_xy_m: object -> robosuite's placement range ((x lo, x hi), (y lo, y hi)) in the world.
        bad_rules: edits of the task file's ``success`` that loading refuses, each with a word of the message.
        parked: bodies robosuite parks out of the scene (unused objects, translucent markers).
    """

    scene: Path
    primitives: tuple[str, ...]
    ranges_xy_m: dict[str, tuple[tuple[float, float], tuple[float, float]]]
    bad_rules: tuple[tuple[Callable[[dict], None], str], ...]
    parked: tuple[str, ...] = ()


TASKS = {
    "pick_place_can": RobosuiteTask(
        CAN, ("pick_upright", "place"), {"Can": ((-0.02, 0.22), (-0.42, -0.08))},
        bad_rules=((lambda t: t["success"]["bins"][0].update(x_range_m=[0.2, 0.1]), "low < high"),
                   (lambda t: t["success"].update(bins=[]), "at least one object"),
                   (lambda t: t["success"]["bins"][0].pop("bin_body"), "bin_body")),
        parked=("Milk_main", "Bread_main", "Cereal_main", "VisualCan_main", "VisualMilk_main", "VisualBread_main",
                "VisualCereal_main")),
    "pick_place_bread": RobosuiteTask(
        BREAD, ("pick", "place"), {"Bread": ((-0.015, 0.215), (-0.415, -0.085))},
        bad_rules=((lambda t: t["success"]["bins"][0].update(y_range_m=[0.2, 0.1]), "low < high"),),
        parked=("Milk_main", "Cereal_main", "Can_main", "VisualCan_main", "VisualMilk_main", "VisualBread_main",
                "VisualCereal_main")),
    "stack": RobosuiteTask(
        STACK, ("pick_upright", "place"), {"cubeA": ((-0.08, 0.08), (-0.08, 0.08)),
                                           "cubeB": ((-0.08, 0.08), (-0.08, 0.08))},
        bad_rules=((lambda t: t["success"].update(pairs=[]), "at least one object"),
                   (lambda t: t["success"]["pairs"][0].update(on="cubeA"), "on itself"),
                   (lambda t: t["success"].update(min_lift_m=-0.04), "positive"),
                   (lambda t: t["success"]["pairs"][0].pop("on"), "'on'"))),
}
BAD_RULES = [(name, edit, words) for name, t in TASKS.items() for edit, words in t.bad_rules]


@pytest.fixture(scope="module")
def scenes():
    return {name: load(t.scene) for name, t in TASKS.items()}


# -- every task of the table ---------------------------------------------------------------

@pytest.mark.parametrize("name", TASKS)
def test_the_scene_has_robosuites_names_and_parks_what_robosuite_parks(scenes, name) -> None:
    scene, spec = scenes[name], TASKS[name]
    data = mujoco.MjData(scene.model)
    scene.reset(data, 10000)
    mujoco.mj_forward(scene.model, data)
    assert tuple(st.primitive for st in scene.task.subtasks) == spec.primitives
    assert tuple(scene.task.robot.finger_bodies) == PADS  # the bodies of robosuite's finger pad geoms
    for body in spec.parked:  # robosuite parks them at (10, 10, 10) or out of sight
        assert np.linalg.norm(data.body(body).xpos) > 5.0, body


@pytest.mark.parametrize("name", TASKS)
def test_placement_is_deterministic_within_robosuites_ranges_at_any_yaw(scenes, name) -> None:
    task, ranges = scenes[name].task, TASKS[name].ranges_xy_m
    a, b = sample_placement(task, 7), sample_placement(task, 7)
    for obj in ranges:
        np.testing.assert_array_equal(a.objects[obj][0], b.objects[obj][0])
    yaws: dict[str, list[float]] = {obj: [] for obj in ranges}
    for seed in range(200):
        placed = sample_placement(task, seed).objects
        for obj, ((x0, x1), (y0, y1)) in ranges.items():
            pos, quat = placed[obj]
            assert x0 <= pos[0] <= x1 and y0 <= pos[1] <= y1, (obj, seed, pos)
            yaws[obj].append(2 * math.atan2(quat[3], quat[0]))
        if len(ranges) > 1:  # no two objects overlap (robosuite's sampler; the cubes' half-diagonals)
            (p, _), (q, _) = (placed[o] for o in ranges)
            assert np.linalg.norm(p[:2] - q[:2]) > 0.02 * math.sqrt(2) + 0.025 * math.sqrt(2)
    for obj, ys in yaws.items():
        assert np.ptp(np.mod(ys, 2 * math.pi)) > 5.0, obj  # any yaw


@pytest.mark.parametrize("name", TASKS)
def test_a_settled_reset_is_free_and_not_a_success(scenes, name) -> None:
    scene = scenes[name]
    model = scene.model
    data = mujoco.MjData(model)
    scene.reset(data, 10001)
    for _ in range(200):
        mujoco.mj_step(model, data)
    assert {s.value for s in object_states(model, data, scene.task).values()} == {"free"}
    assert not task_success(model, data, scene.task)


@pytest.mark.parametrize(("name", "edit", "words"), BAD_RULES)
def test_bad_success_rules_are_refused_in_one_line(tmp_path, name, edit, words) -> None:
    with pytest.raises(InvalidTask, match=words) as info:
        load(scene_with_task_edit(tmp_path, TASKS[name].scene, edit))
    assert "\n" not in str(info.value)


@pytest.mark.slow
@pytest.mark.parametrize("name", TASKS)
def test_oracle_episodes_succeed_and_the_log_alone_agrees(tmp_path, name) -> None:
    """Success recomputed from the log alone; for a contact rule, the last logged state rebuilt in the scene
    gives the contacts."""
    from hsim.tools.inspect_log import contacts_from_log, inspect_episode
    from hsim.log.reader import read_episode

    scene = TASKS[name].scene
    config = RunConfig(scene=scene, perception="oracle", episodes=2, seed=10000, workers=1, out_dir=tmp_path / "r",
                       log_process=False)
    task = load(scene).task
    for e in run_episodes(config, progress=False, on_note=None)["episodes_list"]:
        assert e["success"], e["failure"]
        assert inspect_episode(e["mcap"])["success_from_tf"]["success"] is True
        if task.success.needs_contacts:
            contacts = contacts_from_log(read_episode(e["mcap"]), task)
            assert ON_B in contacts and not {PAD1, PAD2} <= contacts


# -- PickPlaceCan's bin rule -------------------------------------------------------------

def _can_world(can_xyz, grip_xyz):
    return WorldPoints(objects={"Can": np.array(can_xyz)}, bodies={"bin2": np.array([0.1, 0.28, 0.8])},
                       grip_world_m=np.array(grip_xyz))


@pytest.mark.parametrize(("can", "inside"), [
    ((0.15, 0.34, 0.86), True),
    ((0.099, 0.34, 0.86), False), ((0.296, 0.34, 0.86), False),   # robosuite's x bounds: 0.10 < x < 0.295
    ((0.15, 0.279, 0.86), False), ((0.15, 0.526, 0.86), False),   # 0.28 < y < 0.525
    ((0.15, 0.34, 0.799), False), ((0.15, 0.34, 0.901), False),   # 0.80 < z < 0.90
])
def test_the_rule_from_data_is_robosuites_quadrant_for_the_can(scenes, can, inside) -> None:
    rule = scenes["pick_place_can"].task.success
    far = (0.15, 0.34, 1.2)
    assert rule.placed(_can_world(can, far), 0.82) == {"Can": inside}
    assert rule.judge(_can_world(can, far), 0.82) == {"Can": inside}
    assert rule.judge(_can_world(can, (can[0], can[1], can[2] + 0.03)), 0.82) == {"Can": False}  # gripper too close
    assert rule.min_gripper_clearance_m == pytest.approx(math.atanh(0.4) / 10.0)  # robosuite's ~4.24 cm


def test_the_drop_is_over_the_reachable_corner_of_the_quadrant_seen_at_the_dividers(scenes) -> None:
    """The place keypoint is the crossing of bin2's dividers (their top, a feature in the heightmap); the
    release point it gives lies over the can's quadrant, clear of the dividers by more than the can's radius."""
    scene = scenes["pick_place_can"]
    data = mujoco.MjData(scene.model)
    scene.reset(data, 0)
    place = scene.task.subtasks[-1]
    kp = next(k for k in scene.task.keypoints if k.name == place.keypoints[0])
    cross = keypoint_pos_world(scene.model, data, kp)
    np.testing.assert_allclose(cross, [0.1, 0.28, 0.9], atol=1e-9)  # bin2's origin, the dividers' top
    p = place.target_world_m(cross)
    assert 0.10 + 0.025 + 0.01 < p[0] < 0.295 - 0.025 and 0.28 + 0.025 + 0.01 < p[1] < 0.525 - 0.025


def test_training_a_task_with_fewer_keypoints_than_classes_is_refused_in_one_line(tmp_path, capsys) -> None:
    from hsim.cli import main

    def drop_can_top(task):
        task["keypoints"] = [k for k in task["keypoints"] if k["name"] != "Can_top"]

    scene = scene_with_task_edit(tmp_path, CAN, drop_can_top)
    code = main(["train", str(scene), "--demos", str(tmp_path / "no_demos"), "--out", str(tmp_path / "x.pt")])
    lines = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert code != 0 and len(lines) == 1 and "2 keypoints for 3 classes" in lines[0], lines


# -- Stack's contact rule and its grasp ---------------------------------------------------

def _stack_world(a_z, contacts):
    return WorldPoints(objects={"cubeA": np.array([0.0, 0.0, a_z]), "cubeB": np.array([0.0, 0.0, 0.825])},
                       bodies={}, grip_world_m=np.array([0.0, 0.0, 1.2]), contacts=frozenset(contacts),
                       object_bodies={"cubeA": "cubeA_main", "cubeB": "cubeB_main"}, finger_bodies=PADS)


@pytest.mark.parametrize(("a_z", "contacts", "placed", "success"), [
    (0.87, [ON_B], True, True),                 # lifted, on cubeB, let go
    (0.8399, [ON_B], False, False),             # robosuite: cubeA z > table + 0.04
    (0.87, [], False, False),                   # not touching cubeB
    (0.87, [ON_B, PAD1, PAD2], True, False),    # still grasped: both pads touch it
    (0.87, [ON_B, PAD1], True, True),           # one pad is no grasp (robosuite's _check_grasp)
])
def test_the_rule_from_data_is_robosuites_r_stack(scenes, a_z, contacts, placed, success) -> None:
    task = scenes["stack"].task
    assert [o.body for o in task.objects] == ["cubeA_main", "cubeB_main"] and task.table_top_z_m == pytest.approx(0.80)
    rule = task.success
    assert rule.needs_contacts and rule.target_bodies == ()
    assert rule.placed(_stack_world(a_z, contacts), 0.80) == {"cubeA": placed}
    assert rule.judge(_stack_world(a_z, contacts), 0.80) == {"cubeA": success}


def _settled(scene, a_xy, b_xy, a_z):
    model = scene.model
    data = mujoco.MjData(model)
    scene.reset(data, 0)
    for name, xy, z in (("cubeA", a_xy, a_z), ("cubeB", b_xy, 0.826)):
        adr = scene.joint_qpos_adr(scene.task.object(name).joint)
        data.qpos[adr:adr + 7] = [xy[0], xy[1], z, 1.0, 0.0, 0.0, 0.0]
    data.qvel[:] = 0.0
    for _ in range(300):
        mujoco.mj_step(model, data)
    return model, data


def test_contacts_in_the_simulator_decide_success(scenes) -> None:
    scene = scenes["stack"]
    model, data = _settled(scene, (0.0, 0.0), (0.0, 0.0), 0.872)  # cubeA dropped onto cubeB
    assert task_success(model, data, scene.task)
    assert object_states(model, data, scene.task)["cubeA"].value == "placed"
    model, data = _settled(scene, (0.05, -0.05), (-0.05, 0.05), 0.821)  # side by side on the table
    assert not task_success(model, data, scene.task)
    assert object_states(model, data, scene.task)["cubeA"].value == "free"


def test_the_fingers_turn_away_from_a_neighbour_only_when_it_is_close() -> None:
    axis = np.array([0.0, 0.0, 0.82])
    closing = np.array([0.0, 1.0, 0.0])
    assert clear_closing_turn_rad(axis, closing, np.zeros((0, 2))) == 0.0  # alone (the can): as before
    assert clear_closing_turn_rad(axis, closing, np.array([[0.0, 0.3]])) == 0.0  # far away
    near = np.array([[0.0, 0.06]])  # a second cube 6 cm along the closing direction: a fingertip 1.5 cm off it
    assert fingertip_clearance_m(axis, closing, near) < FINGER_CLEAR_M
    turn = clear_closing_turn_rad(axis, closing, near)
    assert turn == pytest.approx(math.pi / 2)  # closing square to it
    c, s = math.cos(turn), math.sin(turn)
    turned = np.array([c * closing[0] - s * closing[1], s * closing[0] + c * closing[1], 0.0])
    assert fingertip_clearance_m(axis, turned, near) > FINGER_CLEAR_M


# -- PickPlaceBread's quadrant and its grasp across the flat faces -----------------------------

@pytest.fixture(scope="module")
def bread_scene(scenes):
    return scenes["pick_place_bread"]


@pytest.fixture(scope="module")
def robosuite_bread():
    """robosuite 1.5.1's own PickPlaceBread (single_object_mode=2, object_type="bread"): the referee."""
    robosuite = pytest.importorskip("robosuite")
    env = robosuite.make("PickPlaceBread", robots="Panda", has_renderer=False, has_offscreen_renderer=False,
                         use_camera_obs=False)
    yield env
    env.close()


def test_the_placement_is_robosuites_sampler_for_the_bread(bread_scene, robosuite_bread) -> None:
    """robosuite's sampler: bin1's floor less 5 cm each side, less the bread's horizontal radius
    (ensure_object_boundary_in_range), about bin1's position, any yaw."""
    env = robosuite_bread
    sampler = env.placement_initializer.samplers["CollisionObjectSampler"]
    bread = env.objects[env.object_id]
    assert bread.name == "Bread" and env.object_id == env.object_to_id["bread"]
    p = bread_scene.task.object("Bread").placement
    r = bread.horizontal_radius
    np.testing.assert_allclose(p.x_range_m, [sampler.x_range[0] + r, sampler.x_range[1] - r], atol=1e-9)
    np.testing.assert_allclose(p.y_range_m, [sampler.y_range[0] + r, sampler.y_range[1] - r], atol=1e-9)
    assert p.horizontal_radius_m == pytest.approx(r)
    np.testing.assert_allclose(p.reference_pos_m[:2], sampler.reference_pos[:2])
    assert sampler.rotation is None and tuple(p.yaw_range_rad) == pytest.approx((0.0, 2 * math.pi))  # any yaw


def test_the_bread_rests_where_the_task_says(bread_scene) -> None:
    """Settled in bin1, the bread's origin is at ``rest_z_m``, the plane of its two grasp keypoints; free, not
    held, and the task not done."""
    model = bread_scene.model
    data = mujoco.MjData(model)
    bread_scene.reset(data, 10001)
    for _ in range(300):
        mujoco.mj_step(model, data)
    p = bread_scene.task.object("Bread").placement
    assert data.body("Bread_main").xpos[2] == pytest.approx(p.rest_z_m, abs=1e-3)
    for k in bread_scene.task.keypoints:
        if k.body == "Bread_main":
            assert k.plane_z_m == pytest.approx(p.rest_z_m)
    assert object_states(model, data, bread_scene.task)["Bread"].value == "free"
    assert not task_success(model, data, bread_scene.task)


def _world(bread_xyz, grip_xyz, bin2=(0.1, 0.28, 0.8)):
    return WorldPoints(objects={"Bread": np.array(bread_xyz, dtype=float)}, bodies={"bin2": np.array(bin2)},
                       grip_world_m=np.array(grip_xyz, dtype=float))


@pytest.mark.parametrize(("bread", "inside"), [
    ((0.16, 0.16, 0.843), True),
    ((0.099, 0.16, 0.843), False), ((0.296, 0.16, 0.843), False),   # robosuite's x bounds: 0.10 < x < 0.295
    ((0.16, 0.034, 0.843), False), ((0.16, 0.281, 0.843), False),   # 0.035 < y < 0.28
    ((0.16, 0.16, 0.799), False), ((0.16, 0.16, 0.901), False),     # 0.80 < z < 0.90
    ((0.15, 0.34, 0.86), False),                                    # the can's quadrant is not the bread's
])
def test_the_rule_from_data_is_robosuites_quadrant_for_the_bread(bread_scene, bread, inside) -> None:
    rule = bread_scene.task.success
    far = (0.16, 0.16, 1.2)
    assert rule.placed(_world(bread, far), 0.82) == {"Bread": inside}
    assert rule.judge(_world(bread, far), 0.82) == {"Bread": inside}
    assert rule.judge(_world(bread, (bread[0], bread[1], bread[2] + 0.03)), 0.82) == {"Bread": False}  # too close
    assert rule.min_gripper_clearance_m == pytest.approx(math.atanh(0.4) / 10.0)  # robosuite's ~4.24 cm


def test_the_rule_agrees_with_robosuites_own_check_everywhere_around_bin2(bread_scene, robosuite_bread) -> None:
    """robosuite's ``PickPlace.not_in_bin`` for the bread's id, on 4000 seeded points over bin2 and around it
    and on points 1 mm either side of each face of the quadrant: the task file's region says the same."""
    env = robosuite_bread
    rule = bread_scene.task.success
    model = bread_scene.model
    data = mujoco.MjData(model)
    bread_scene.reset(data, 0)
    mujoco.mj_forward(model, data)
    bin2 = data.body("bin2").xpos.copy()
    np.testing.assert_allclose(bin2, env.bin2_pos)
    rng = np.random.default_rng(0)
    pts = list(rng.uniform(bin2 + [-0.3, -0.35, -0.05], bin2 + [0.3, 0.35, 0.15], size=(4000, 3)))
    lo, hi = bin2 + [0.0, -0.245, 0.0], bin2 + [0.195, 0.0, 0.1]
    mid = 0.5 * (lo + hi)
    for axis in range(3):
        for edge in (lo[axis], hi[axis]):
            for d in (-1e-3, 1e-3):
                p = mid.copy()
                p[axis] = edge + d
                pts.append(p)
    inside = 0
    for p in pts:
        theirs = not env.not_in_bin(p, env.object_id)
        ours = rule.placed(_world(p, (0.0, 0.0, 2.0), bin2), 0.82)["Bread"]
        assert ours == theirs, p
        inside += theirs
    assert inside > 100  # the sample reaches into the quadrant


def _bread_mesh_body_frame(model: mujoco.MjModel) -> np.ndarray:
    """(N, 3) the bread's collision mesh vertices in Bread_main's frame, m."""
    g = next(i for i in range(model.ngeom)
             if model.geom_bodyid[i] == model.body("Bread_main").id and model.geom_contype[i])
    mesh = model.geom_dataid[g]
    v = model.mesh_vert[model.mesh_vertadr[mesh]:model.mesh_vertadr[mesh] + model.mesh_vertnum[mesh]]
    R = np.zeros(9)
    mujoco.mju_quat2Mat(R, model.geom_quat[g])
    return v @ R.reshape(3, 3).T + model.geom_pos[g]


def test_the_fingers_close_across_the_breads_flat_faces() -> None:
    """The pick closes the fingers square to Bread_end - Bread_center: Bread_end lies on the body's x axis, so
    they close along its y axis, across the two flat faces the mesh has there (y = +-2 cm at every height, the
    loaf's 4 cm width, well inside the open hand); along x the loaf's ends are rounded (wider at mid-height
    than at the top), where an earlier top-down grasp at the arm's azimuth slipped out (94/100)."""
    task = load(BREAD).task
    end = next(k for k in task.keypoints if k.name == "Bread_end")
    center = next(k for k in task.keypoints if k.name == "Bread_center")
    pick = task.subtasks[0]
    assert pick.keypoints == ("Bread_end", "Bread_center")
    assert end.offset_m[1] == 0.0 and end.offset_m[0] > 0.02  # on the x axis, beyond the pick's 2 cm minimum
    assert task.object("Bread").grasp_offset_m == pytest.approx(-(end.offset_m[0] - center.offset_m[0]))  # at centre
    v = _bread_mesh_body_frame(load_spec(BREAD).compile())
    for z in np.linspace(v[:, 2].min(), v[:, 2].max(), 6):
        layer = v[np.abs(v[:, 2] - z) < 0.004]
        if len(layer):
            assert layer[:, 1].min() == pytest.approx(-0.02, abs=5e-4) and layer[:, 1].max() == pytest.approx(0.02,
                                                                                                        abs=5e-4)
    top = v[v[:, 2] > v[:, 2].max() - 0.003]
    assert np.ptp(top[:, 0]) < np.ptp(v[:, 0]) - 0.004  # the ends are rounded: narrower at the top


def test_the_drop_is_over_the_breads_quadrant_seen_at_the_dividers(bread_scene) -> None:
    """The place keypoint is the crossing of bin2's dividers; the release point it gives lies over the bread's
    quadrant, clear of the dividers and the bin's wall by more than the bread's half-diagonal (3.1 cm)."""
    model = bread_scene.model
    data = mujoco.MjData(model)
    bread_scene.reset(data, 0)
    place = bread_scene.task.subtasks[-1]
    kp = next(k for k in bread_scene.task.keypoints if k.name == place.keypoints[0])
    cross = keypoint_pos_world(model, data, kp)
    np.testing.assert_allclose(cross, [0.1, 0.28, 0.9], atol=1e-9)  # bin2's origin, the dividers' top
    p = place.target_world_m(cross)
    half_diagonal = math.hypot(0.024, 0.02)
    assert 0.10 + half_diagonal + 0.01 < p[0] < 0.295 - half_diagonal
    assert 0.035 + half_diagonal + 0.01 < p[1] < 0.28 - half_diagonal - 0.01
    assert p[2] > 0.9 + 0.04  # the bread's bottom above the dividers when the hand comes over
