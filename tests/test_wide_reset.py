"""Wide resets (MimicGen's D1, D2): peg placement, overlap, reachability rejection, the success rule, the peg's yaw."""

from __future__ import annotations

import itertools
import json
import math
import shutil
from dataclasses import replace

import mujoco
import numpy as np
import pytest

from hsim.actions.place import symmetric_yaw_rad
from hsim.loop import RunConfig, run_episodes
from hsim.loop.runner import summarize
from hsim.world.placement import sample_placement
from hsim.scene import load
from hsim.world.truth import task_success

from .conftest import REPO

D1 = REPO / "scenes" / "nut_assembly_d1.xml"
D2 = REPO / "scenes" / "nut_assembly_d2.xml"


@pytest.fixture(scope="module", params=[D1, D2], ids=["d1", "d2"])
def wide(request):
    return load(request.param)


def test_placement_is_deterministic_per_seed(wide) -> None:
    a, b, c = (sample_placement(wide.task, s) for s in (5, 5, 6))
    for name in ("peg1", "peg2"):
        np.testing.assert_array_equal(a.fixtures[name][0], b.fixtures[name][0])
        assert a.fixtures[name][1] == b.fixtures[name][1]
        assert not np.allclose(a.fixtures[name][0], c.fixtures[name][0])
    for name in ("SquareNut", "RoundNut"):
        np.testing.assert_array_equal(a.objects[name][0], b.objects[name][0])
    d1, d2 = mujoco.MjData(wide.model), mujoco.MjData(wide.model)
    wide.reset(d1, 11)
    wide.reset(d2, 12)
    wide.reset(d2, 11)
    np.testing.assert_array_equal(d1.xpos, d2.xpos)  # the model's pegs are written again at every reset


def test_placements_never_overlap_and_stay_in_range(wide) -> None:
    task = wide.task
    fixtures = {f.name: f for f in task.fixtures}
    for seed in range(300):
        p = sample_placement(task, seed)
        (xy1, yaw1), (xy2, yaw2) = p.fixtures["peg1"], p.fixtures["peg2"]
        assert np.linalg.norm(xy1 - xy2) >= 0.22
        for name, (xy, yaw) in p.fixtures.items():
            f = fixtures[name]
            assert f.x_range_m[0] <= xy[0] - f.reference_xy_m[0] <= f.x_range_m[1]
            assert f.y_range_m[0] <= xy[1] - f.reference_xy_m[1] <= f.y_range_m[1]
            assert f.yaw_range_rad[0] <= yaw <= f.yaw_range_rad[1]
        for o in task.objects:
            pos = p.objects[o.name][0]
            for name, (xy, _) in p.fixtures.items():
                assert np.linalg.norm(pos[:2] - xy) > o.placement.horizontal_radius_m + fixtures[name].horizontal_radius_m
        a, b = (p.objects[o.name][0] for o in task.objects)
        assert np.linalg.norm(a[:2] - b[:2]) > sum(o.placement.horizontal_radius_m for o in task.objects)
        assert 0 <= p.overlap_rejections < p.draws


def test_d2_turns_the_pegs_and_d1_does_not() -> None:
    tasks = {"d1": load(D1).task, "d2": load(D2).task}
    yaws = {n: [sample_placement(task, s).fixtures["peg1"][1] for s in range(50)] for n, task in tasks.items()}
    assert all(y == 0.0 for y in yaws["d1"])
    assert min(yaws["d2"]) >= 0.0 and max(yaws["d2"]) <= math.pi / 2 and np.std(yaws["d2"]) > 0.3


def test_default_task_places_no_fixture(nut_scene) -> None:
    d = mujoco.MjData(nut_scene.model)
    p = nut_scene.reset(d, 3)
    assert p.fixtures == {}
    np.testing.assert_allclose(d.xpos[nut_scene.body_id("peg1")], [0.23, 0.1, 0.85])


def test_success_rule_judges_the_pegs_where_they_were_placed(wide) -> None:
    d = mujoco.MjData(wide.model)
    wide.reset(d, 21)
    peg_xy = {n: d.xpos[wide.body_id(n)][:2].copy() for n in ("peg1", "peg2")}
    assert not np.allclose(peg_xy["peg1"], [0.23, 0.1])

    def drop_on(pegs: dict[str, np.ndarray]) -> bool:
        for obj, peg in (("SquareNut", "peg1"), ("RoundNut", "peg2")):
            adr = wide.joint_qpos_adr(wide.task.object(obj).joint)
            d.qpos[adr:adr + 3] = [*pegs[peg], 0.83]
            d.qpos[adr + 3:adr + 7] = [1, 0, 0, 0]
        mujoco.mj_forward(wide.model, d)
        return task_success(wide.model, d, wide.task)

    assert drop_on(peg_xy)
    assert not drop_on({"peg1": np.array([0.23, 0.1]), "peg2": np.array([0.23, -0.1])})


def test_peg_yaw_from_the_corner_keypoint_has_the_square_symmetry() -> None:
    center = np.array([0.1, -0.2, 0.95])
    for true_yaw in np.linspace(0, math.pi / 2, 7):
        for k in range(4):  # perception may name any of the four corners
            a = math.pi / 4 + true_yaw + k * math.pi / 2
            corner = center + 0.0226 * np.array([math.cos(a), math.sin(a), 0.0])
            yaw = symmetric_yaw_rad(center, corner, math.pi / 4, 4)
            assert -math.pi / 4 <= yaw < math.pi / 4
            assert abs(math.remainder(yaw - true_yaw, math.pi / 2)) < 1e-9


def _far_task(tmp_path, nut_x):
    """D1 with the square nut moved out to x = nut_x (beyond the arm's reach for x >= 0.45)."""
    folder = tmp_path / "far"
    folder.mkdir()
    shutil.copyfile(D1, folder / "nut_assembly_d1.xml")
    task = json.loads(D1.with_suffix(".task.json").read_text())
    task["objects"][0]["placement"]["x_range_m"] = [nut_x, nut_x]
    task["objects"][0]["placement"]["y_range_m"] = [0.0, 0.0]
    task["fixtures"][0]["x_range_m"] = [-0.1, -0.1]
    task["fixtures"][0]["y_range_m"] = [-0.2, -0.2]
    task["fixtures"][1]["x_range_m"] = [0.1, 0.1]
    task["fixtures"][1]["y_range_m"] = [0.2, 0.2]
    task["objects"][1]["placement"]["x_range_m"] = [-0.05, -0.05]
    task["objects"][1]["placement"]["y_range_m"] = [0.25, 0.25]
    (folder / "nut_assembly_d1.task.json").write_text(json.dumps(task))
    return folder / "nut_assembly_d1.xml"


def test_an_unreachable_sample_is_rejected_not_run_and_counted(tmp_path) -> None:
    scene = _far_task(tmp_path, 0.5)
    config = RunConfig(scene=scene, perception="oracle", episodes=2, seed=10000, workers=1, log=False,
                       out_dir=tmp_path / "run")
    summary = run_episodes(config, progress=False, on_note=None)
    for e in summary["episodes_list"]:
        assert e["failure_kind"] == "unreachable_sample" and e["accepted"] is False
        assert "pick_SquareNut" in e["failure"] and e["sim_s"] == 0.0
    assert summary["rejected"] == {"unreachable": 2} and summary["accepted_episodes"] == 0
    assert summary["rejection_rate_unreachable"] == 1.0


def test_wide_reset_figures_count_each_reason() -> None:
    def entry(seed, success, accepted, redraws):
        return {"seed": seed, "success": success, "failure_kind": None if success else "unreachable_sample",
                "accepted": accepted, "placement": {"draws": 5, "overlap_rejections": redraws},
                "stats": {"ik_time": {}, "ruckig_time": {}, "ik_max_pos_err_mm": 0, "ik_max_rot_err_deg": 0,
                          "max_torque_ratio": 0, "joint_limit_violation_rad": 0, "nan": False}}

    config = RunConfig(scene=D1, perception="oracle", episodes=4, seed=10000, log=False)
    s = summarize(config, [entry(1, True, True, 1), entry(2, False, False, 2), entry(3, True, True, 0),
                           entry(4, False, True, 1)])
    assert s["success_rate"] == 0.5 and s["accepted_episodes"] == 3
    assert s["success_rate_accepted"] == pytest.approx(2 / 3)
    assert s["rejected"] == {"unreachable": 1} and s["rejection_rate_unreachable"] == 0.25
    assert s["overlap_redraw_rate"] == pytest.approx(4 / 20)


@pytest.mark.parametrize("perception", ["oracle", "seanet"])
@pytest.mark.parametrize("path", [D1, D2], ids=["d1", "d2"])
def test_episode_on_a_wide_reset_succeeds_and_logs_the_pegs(tmp_path, path, perception) -> None:
    """The oracle and SEA Net (each wide reset's shipped checkpoint) solve a seeded wide reset, and the log
    judges it from the pegs where the reset put them."""
    from hsim.tools.inspect_log import inspect_episode

    config = RunConfig(scene=path, perception=perception, episodes=1, seed=10001, workers=1,
                       out_dir=tmp_path / "r", log_process=False)
    e = run_episodes(config, progress=False, on_note=None)["episodes_list"][0]
    assert e["accepted"] and e["success"], e["failure"]
    report = inspect_episode(e["mcap"])
    assert report["success_from_tf"]["success"] is True


def test_place_turns_start_at_the_peg_yaw_and_cover_the_symmetry() -> None:
    from controllers.primitives import place_turns_rad

    turns = place_turns_rad(math.radians(80), math.pi / 2)
    assert math.isclose(turns[0], math.radians(-10))  # 80 deg is -10 deg for a square peg
    assert len(turns) == 4 and len({round(math.remainder(t - turns[0], 2 * math.pi), 6) for t in turns}) == 4
    assert place_turns_rad(0.3, None) == [0.3]  # a peg without symmetry: one turn, as before


def test_a_place_with_a_yaw_keypoint_takes_one_or_two_keypoints() -> None:
    from hsim.errors import InvalidTask
    from hsim.world.task import task_from_dict

    raw = json.loads(D2.with_suffix(".task.json").read_text())
    task_from_dict(raw)
    raw["subtasks"][1]["keypoints"] = ["peg1_top", "peg1_corner", "peg2_top"]
    from hsim.scene.validation import check_task

    with pytest.raises(InvalidTask, match="takes 1 to 2 keypoints"):
        check_task(task_from_dict(raw))


def test_rerendered_frames_put_the_pegs_where_the_demonstration_had_them(wide) -> None:
    from hsim.demos.rerender import FrameRenderer, KinematicState

    d = mujoco.MjData(wide.model)
    wide.reset(d, 33)
    bodies = [o.body for o in wide.task.objects] + [f.body for f in wide.task.fixtures]
    state = KinematicState(0.0, {j: float(d.qpos[wide.joint_qpos_adr(j)]) for j in wide.task.robot.arm_joints},
                           {b: (d.xpos[wide.body_id(b)].copy(), d.xquat[wide.body_id(b)].copy()) for b in bodies})
    expected = d.xpos[wide.body_id("peg1")].copy()
    with FrameRenderer(wide, rgb=False) as r:  # its own reset (seed 0) put the pegs elsewhere
        frame = r.render(state)
    np.testing.assert_allclose(r.data.xpos[wide.body_id("peg1")], expected, atol=1e-9)
    k = wide.task.keypoint_index("peg1_top")
    np.testing.assert_allclose(frame.keypoints_world_m[k][:2], expected[:2], atol=1e-9)


@pytest.mark.parametrize("edit, words", [
    (lambda t: t["fixtures"][0].update(x_range_m=[0.3, -0.1]), "min > max"),
    (lambda t: t["fixtures"][0].pop("body"), "malformed task data"),
    (lambda t: t["fixtures"][1].update(name="peg1"), "duplicate names"),
    (lambda t: t["keypoints"][2].update(symmetry_order=0), "symmetry_order"),
    (lambda t: t.update(min_fixture_distance_m=-1), "min_fixture_distance_m"),
])
def test_bad_fixture_data_is_refused_in_one_line(edit, words) -> None:
    from hsim.errors import InvalidTask
    from hsim.world.task import task_from_dict

    raw = json.loads(D2.with_suffix(".task.json").read_text())
    edit(raw)
    with pytest.raises(InvalidTask, match=words) as info:
        task_from_dict(raw)
    assert "\n" not in str(info.value)
