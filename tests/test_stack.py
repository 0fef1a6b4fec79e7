"""robosuite's Stack through the loop: the scene, its contact-based success rule as data, the clear grasp, the log."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from hsim.actions.pick_upright import FINGER_CLEAR_M, clear_closing_turn_rad, fingertip_clearance_m
from hsim.errors import InvalidTask
from hsim.loop import RunConfig, run_episodes
from hsim.placement import sample_placement
from hsim.scene import load
from hsim.success.base import WorldPoints
from hsim.truth import object_states, task_success

from .conftest import REPO, scene_with_task_edit

STACK = REPO / "scenes" / "stack.xml"
PADS = ("gripper0_right_finger_joint1_tip", "gripper0_right_finger_joint2_tip")


@pytest.fixture(scope="module")
def stack_scene():
    return load(STACK)


def test_the_scene_has_robosuites_names_and_ranges(stack_scene) -> None:
    task = stack_scene.task
    assert [o.body for o in task.objects] == ["cubeA_main", "cubeB_main"]
    assert task.table_top_z_m == pytest.approx(0.80)
    assert tuple(task.robot.finger_bodies) == PADS  # the bodies of robosuite's finger pad geoms
    yaws = []
    for seed in range(200):
        placed = sample_placement(task, seed).objects
        (a, qa), (b, _) = placed["cubeA"], placed["cubeB"]
        for p in (a, b):
            assert -0.08 <= p[0] <= 0.08 and -0.08 <= p[1] <= 0.08  # robosuite's sampler
        assert np.linalg.norm(a[:2] - b[:2]) > 0.02 * math.sqrt(2) + 0.025 * math.sqrt(2)  # no overlap
        yaws.append(2 * math.atan2(qa[3], qa[0]))
    assert np.ptp(np.mod(yaws, 2 * math.pi)) > 5.0  # any yaw


def _world(a_z, contacts):
    return WorldPoints(objects={"cubeA": np.array([0.0, 0.0, a_z]), "cubeB": np.array([0.0, 0.0, 0.825])},
                       bodies={}, grip_world_m=np.array([0.0, 0.0, 1.2]), contacts=frozenset(contacts),
                       object_bodies={"cubeA": "cubeA_main", "cubeB": "cubeB_main"}, finger_bodies=PADS)


ON_B = ("cubeA_main", "cubeB_main")
PAD1, PAD2 = (("cubeA_main", PADS[0]), ("cubeA_main", PADS[1]))


@pytest.mark.parametrize(("a_z", "contacts", "placed", "success"), [
    (0.87, [ON_B], True, True),                 # lifted, on cubeB, let go
    (0.8399, [ON_B], False, False),             # robosuite: cubeA z > table + 0.04
    (0.87, [], False, False),                   # not touching cubeB
    (0.87, [ON_B, PAD1, PAD2], True, False),    # still grasped: both pads touch it
    (0.87, [ON_B, PAD1], True, True),           # one pad is no grasp (robosuite's _check_grasp)
])
def test_the_rule_from_data_is_robosuites_r_stack(stack_scene, a_z, contacts, placed, success) -> None:
    rule = stack_scene.task.success
    assert rule.needs_contacts and rule.target_bodies == ()
    assert rule.placed(_world(a_z, contacts), 0.80) == {"cubeA": placed}
    assert rule.judge(_world(a_z, contacts), 0.80) == {"cubeA": success}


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


def test_contacts_in_the_simulator_decide_success(stack_scene) -> None:
    model, data = _settled(stack_scene, (0.0, 0.0), (0.0, 0.0), 0.872)  # cubeA dropped onto cubeB
    assert task_success(model, data, stack_scene.task)
    assert object_states(model, data, stack_scene.task)["cubeA"].value == "placed"
    model, data = _settled(stack_scene, (0.05, -0.05), (-0.05, 0.05), 0.821)  # side by side on the table
    assert not task_success(model, data, stack_scene.task)
    assert object_states(model, data, stack_scene.task)["cubeA"].value == "free"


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


@pytest.mark.parametrize(("edit", "words"), [
    (lambda t: t["success"].update(pairs=[]), "at least one object"),
    (lambda t: t["success"]["pairs"][0].update(on="cubeA"), "on itself"),
    (lambda t: t["success"].update(min_lift_m=-0.04), "positive"),
    (lambda t: t["success"]["pairs"][0].pop("on"), "'on'"),
])
def test_bad_stack_rules_are_refused_in_one_line(tmp_path, edit, words) -> None:
    with pytest.raises(InvalidTask, match=words) as info:
        load(scene_with_task_edit(tmp_path, STACK, edit))
    assert "\n" not in str(info.value)


@pytest.mark.slow
def test_oracle_episodes_succeed_and_the_log_alone_agrees(tmp_path) -> None:
    """Success recomputed from the log alone: the last logged state rebuilt in the scene gives the contacts."""
    from hsim.inspect_log import contacts_from_log, inspect_episode
    from hsim.log.reader import read_episode

    config = RunConfig(scene=STACK, perception="oracle", episodes=2, seed=10000, workers=1, out_dir=tmp_path / "r",
                       log_process=False)
    for e in run_episodes(config, progress=False, on_note=None)["episodes_list"]:
        assert e["success"], e["failure"]
        assert inspect_episode(e["mcap"])["success_from_tf"]["success"] is True
        contacts = contacts_from_log(read_episode(e["mcap"]), load(STACK).task)
        assert ON_B in contacts and not {PAD1, PAD2} <= contacts
