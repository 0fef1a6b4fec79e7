"""robosuite's PickPlaceCan through the loop: the scene, its success rule as data, the upright pick, the log."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from hsim.errors import InvalidTask
from hsim.loop import RunConfig, run_episodes
from hsim.placement import sample_placement
from hsim.scene import load
from hsim.success.base import WorldPoints
from hsim.truth import keypoint_pos_world, object_states, task_success

from .conftest import REPO, scene_with_task_edit

CAN = REPO / "scenes" / "pick_place_can.xml"


@pytest.fixture(scope="module")
def can_scene():
    return load(CAN)


def test_the_scene_has_robosuites_names_and_parks_the_other_objects(can_scene) -> None:
    model = can_scene.model
    data = mujoco.MjData(model)
    can_scene.reset(data, 10000)
    for name in ("Milk_main", "Bread_main", "Cereal_main"):  # robosuite parks them at (10, 10, 10)
        assert np.linalg.norm(data.xpos[model.body(name).id][:2]) > 10.0
    can = data.xpos[model.body("Can_main").id]
    assert -0.02 <= can[0] <= 0.22 and -0.42 <= can[1] <= -0.08  # robosuite's range for the can in bin1
    assert [st.primitive for st in can_scene.task.subtasks] == ["pick_upright", "place"]


def test_placement_is_deterministic_and_in_bin1(can_scene) -> None:
    a, b = sample_placement(can_scene.task, 7), sample_placement(can_scene.task, 7)
    np.testing.assert_array_equal(a.objects["Can"][0], b.objects["Can"][0])
    yaws = []
    for seed in range(200):
        pos, quat = sample_placement(can_scene.task, seed).objects["Can"]
        assert -0.02 <= pos[0] <= 0.22 and -0.42 <= pos[1] <= -0.08
        yaws.append(2 * math.atan2(quat[3], quat[0]))
    assert np.ptp(np.mod(yaws, 2 * math.pi)) > 5.0  # any yaw


def _world(can_xyz, grip_xyz):
    return WorldPoints(objects={"Can": np.array(can_xyz)}, bodies={"bin2": np.array([0.1, 0.28, 0.8])},
                       grip_world_m=np.array(grip_xyz))


@pytest.mark.parametrize(("can", "inside"), [
    ((0.15, 0.34, 0.86), True),
    ((0.099, 0.34, 0.86), False), ((0.296, 0.34, 0.86), False),   # robosuite's x bounds: 0.10 < x < 0.295
    ((0.15, 0.279, 0.86), False), ((0.15, 0.526, 0.86), False),   # 0.28 < y < 0.525
    ((0.15, 0.34, 0.799), False), ((0.15, 0.34, 0.901), False),   # 0.80 < z < 0.90
])
def test_the_rule_from_data_is_robosuites_quadrant_for_the_can(can_scene, can, inside) -> None:
    rule = can_scene.task.success
    far = (0.15, 0.34, 1.2)
    assert rule.placed(_world(can, far), 0.82) == {"Can": inside}
    assert rule.judge(_world(can, far), 0.82) == {"Can": inside}
    assert rule.judge(_world(can, (can[0], can[1], can[2] + 0.03)), 0.82) == {"Can": False}  # gripper too close
    assert rule.min_gripper_clearance_m == pytest.approx(math.atanh(0.4) / 10.0)  # robosuite's ~4.24 cm


def test_the_resting_can_is_free_not_held(can_scene) -> None:
    model = can_scene.model
    data = mujoco.MjData(model)
    can_scene.reset(data, 10001)
    for _ in range(200):
        mujoco.mj_step(model, data)
    assert object_states(model, data, can_scene.task)["Can"].value == "free"
    assert not task_success(model, data, can_scene.task)


@pytest.mark.parametrize(("edit", "words"), [
    (lambda t: t["success"]["bins"][0].update(x_range_m=[0.2, 0.1]), "low < high"),
    (lambda t: t["success"].update(bins=[]), "at least one object"),
    (lambda t: t["success"]["bins"][0].pop("bin_body"), "bin_body"),
])
def test_bad_bin_regions_are_refused_in_one_line(tmp_path, edit, words) -> None:
    with pytest.raises(InvalidTask, match=words) as info:
        load(scene_with_task_edit(tmp_path, CAN, edit))
    assert "\n" not in str(info.value)


@pytest.mark.slow
def test_oracle_episodes_succeed_and_the_log_alone_agrees(tmp_path) -> None:
    from hsim.inspect_log import inspect_episode

    config = RunConfig(scene=CAN, perception="oracle", episodes=2, seed=10000, workers=1, out_dir=tmp_path / "r",
                       log_process=False)
    for e in run_episodes(config, progress=False, on_note=None)["episodes_list"]:
        assert e["success"], e["failure"]
        report = inspect_episode(e["mcap"])
        assert report["success_from_tf"]["success"] is True


def test_the_drop_is_over_the_reachable_corner_of_the_quadrant_seen_at_the_dividers(can_scene) -> None:
    """The place keypoint is the crossing of bin2's dividers (their top, a feature in the heightmap); the
    release point it gives lies over the can's quadrant, clear of the dividers by more than the can's radius."""
    model = can_scene.model
    data = mujoco.MjData(model)
    can_scene.reset(data, 0)
    place = next(s for s in can_scene.task.subtasks if s.primitive == "place")
    kp = next(k for k in can_scene.task.keypoints if k.name == place.keypoints[0])
    cross = keypoint_pos_world(model, data, kp)
    np.testing.assert_allclose(cross, [0.1, 0.28, 0.9], atol=1e-9)  # bin2's origin, the dividers' top
    p = place.target_world_m(cross)
    assert 0.10 + 0.025 + 0.01 < p[0] < 0.295 - 0.025 and 0.28 + 0.025 + 0.01 < p[1] < 0.525 - 0.025


def test_robosuite_markers_are_parked(can_scene) -> None:
    """robosuite's translucent Visual* markers would show a second can in bin2: the scene parks them."""
    data = mujoco.MjData(can_scene.model)
    can_scene.reset(data, 0)
    mujoco.mj_forward(can_scene.model, data)
    for name in ("VisualCan_main", "VisualMilk_main", "VisualBread_main", "VisualCereal_main"):
        assert np.linalg.norm(data.body(name).xpos) > 5.0


def test_training_a_task_with_fewer_keypoints_than_classes_is_refused_in_one_line(tmp_path) -> None:
    import subprocess
    import sys

    def drop_can_top(task):
        task["keypoints"] = [k for k in task["keypoints"] if k["name"] != "Can_top"]

    scene = scene_with_task_edit(tmp_path, CAN, drop_can_top)
    proc = subprocess.run([sys.executable, "-m", "hsim", "train", str(scene), "--demos",
                           str(tmp_path / "no_demos"), "--out", str(tmp_path / "x.pt")],
                          capture_output=True, text=True, timeout=120)
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert proc.returncode != 0 and len(lines) == 1 and "2 keypoints for 3 classes" in lines[0], proc.stderr
