"""Leaning picks on the wide resets: the tilted grip frame, the clearance check, the choice, the closed loop.

Keypoints and peg poses are the simulator's here (the test stands in for perception and for the scene
generator); the loop's own run, at the end, perceives everything.
"""

from __future__ import annotations

import json
import math

import mujoco
import numpy as np
import pytest

from controllers import InvalidConfig, InvalidTarget, MotionPrimitives, RobotIO, TargetUnreachable, Workspace, bind
from controllers.clearance import HandClearance
from controllers.pick_choice import PickSearch, PlaceGoal, choose_pick
from controllers.primitives import R_world_grip_tilted, R_world_grip_topdown, fingertip_depth_tilted_m
from controllers.trajectory import TrajectoryConfig, plan
from hsim.actions.place import target_yaw_and_period
from hsim.loop import RunConfig, run_episodes
from hsim.scene import load
from hsim.world.truth import keypoint_pos_world

from .conftest import REPO

D1 = REPO / "scenes" / "nut_assembly_d1.xml"
D2 = REPO / "scenes" / "nut_assembly_d2.xml"
BLOCKED_D1 = 10007  # D1: the round nut's handle lies beside peg2; straight down, the open hand hits it
FAR_D2 = 10013      # D2: the round nut lies beyond the arm's top-down reach


@pytest.fixture(scope="module")
def d1():
    scene = load(D1)
    data = mujoco.MjData(scene.model)
    scene.reset(data, 0)
    robot = bind(scene.task.robot, scene.model)
    prims = MotionPrimitives(robot, Workspace.for_robot(robot, data, scene.task.table_top_z_m))
    return scene, robot, prims


def _sample(scene, robot, seed, nut):
    """(data, handle, centre, place goal, clearance with the true peg poses) of ``nut`` at ``seed``."""
    task, model = scene.task, scene.model
    data = mujoco.MjData(model)
    scene.reset(data, seed)
    kp = {k.name: k for k in task.keypoints}

    def point(name):
        return keypoint_pos_world(model, data, kp[name])

    place = next(s for s in task.subtasks if s.primitive == "place" and s.object == nut)
    yaw, period = target_yaw_and_period(task, place.keypoints, {n: point(n) for n in place.keypoints})
    clearance = HandClearance(robot, [f.body for f in task.fixtures])
    clearance.set_poses({f.body: (data.xpos[model.body(f.body).id].copy(), data.xquat[model.body(f.body).id].copy())
                         for f in task.fixtures})
    return data, point(f"{nut}_handle"), point(f"{nut}_center"), PlaceGoal(point(place.keypoints[0]), yaw, period), clearance


def test_a_tilted_grip_frame_turns_about_the_closing_axis_only() -> None:
    for yaw in (-2.0, 0.0, 0.7, 3.0):
        assert np.array_equal(R_world_grip_tilted(yaw, 0.0), R_world_grip_topdown(yaw))  # exactly, not nearly
        for tilt in (-0.6, -0.2, 0.35):
            R = R_world_grip_tilted(yaw, tilt)
            np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
            assert np.linalg.det(R) == pytest.approx(1.0)
            np.testing.assert_allclose(R[:, 0], R_world_grip_topdown(yaw)[:, 0], atol=1e-12)  # the closing axis
            assert math.degrees(math.acos(-R[2, 2])) == pytest.approx(math.degrees(abs(tilt)))
    assert fingertip_depth_tilted_m(0.009, 0.012, 0.0) == 0.009
    assert fingertip_depth_tilted_m(0.009, 0.012, math.radians(30)) > 0.009 + 0.004  # a corner reaches lower


def test_a_lean_moves_the_wrist_out_along_the_handle_and_keeps_the_fingertips_off_the_table(d1) -> None:
    scene, robot, prims = d1
    data, handle, center, goal, _ = _sample(scene, robot, 10000, "SquareNut")
    q0 = np.array(scene.task.robot.init_qpos)
    wrist = scene.model.jnt_bodyid[robot.arm_joint_ids[-1]]
    out = {}
    for lean_deg in (0, 35, -35):
        plan = prims.plan_pick(q0, handle, center, 0.0075, goal.peg_top_world_m, lean_rad=math.radians(lean_deg))
        data.qpos[robot.arm_qpos_adr] = plan.q_grasp
        mujoco.mj_kinematics(scene.model, data)
        out[lean_deg] = float((data.xpos[wrist] - plan.p_grasp) @ plan.u)
        depth = fingertip_depth_tilted_m(prims.config.fingertip_depth_m, prims.config.fingertip_half_width_m,
                                         math.radians(lean_deg))
        assert plan.p_grasp[2] - depth >= scene.task.table_top_z_m + 0.002 - 1e-9
        assert math.degrees(abs(plan.tilt_rad)) == pytest.approx(abs(lean_deg), abs=1e-6)
    assert out[35] > out[0] + 0.05 and out[-35] < out[0] - 0.05


def test_a_leaning_pick_places_the_object_level_with_its_centre_on_the_peg(d1) -> None:
    scene, robot, prims = d1
    data, handle, center, goal, _ = _sample(scene, robot, 10000, "SquareNut")
    q0 = np.array(scene.task.robot.init_qpos)
    plan = prims.plan_pick(q0, handle, center, 0.0075, goal.peg_top_world_m, lean_rad=math.radians(35))
    record = plan.grasp_record()
    _, q_release, _ = prims.plan_place(plan.q_lift, goal.peg_top_world_m, record, goal.yaw_rad, goal.period_rad)
    data.qpos[robot.arm_qpos_adr] = q_release
    mujoco.mj_kinematics(scene.model, data)
    p, R = RobotIO(robot, data).grip_pose()
    turn = R @ plan.R.T  # the held object's rotation from the pick to the release: about world z only
    assert turn[2, 2] == pytest.approx(1.0, abs=1e-3)
    released = p + R @ record.center_grip_m
    expected = goal.peg_top_world_m - np.array([0.0, 0.0, prims.config.release_depth_m])
    assert np.linalg.norm(released - expected) < 2e-3


def test_choose_pick_leans_only_where_straight_down_is_blocked(d1) -> None:
    scene, robot, prims = d1
    q0 = np.array(scene.task.robot.init_qpos)
    data, handle, center, goal, clearance = _sample(scene, robot, BLOCKED_D1, "RoundNut")
    with pytest.raises(TargetUnreachable, match="hit peg2"):
        choose_pick(prims, q0, handle, center, 0.0095, goal, clearance, PickSearch(leans_rad=(0.0,)))
    choice = choose_pick(prims, q0, handle, center, 0.0095, goal, clearance)
    assert choice.lean_rad != 0.0
    assert clearance.hit_path(plan(choice.plan.q_pre, choice.plan.q_grasp, prims.trajectory_config, straight=True).q_rad) is None
    data, handle, center, goal, clearance = _sample(scene, robot, 10000, "SquareNut")
    assert choose_pick(prims, q0, handle, center, 0.0075, goal, clearance).lean_rad == 0.0


def test_hand_clearance_refuses_bad_input_and_sees_a_peg_at_the_hand(d1) -> None:
    scene, robot, _ = d1
    with pytest.raises(InvalidConfig, match="not in the model"):
        HandClearance(robot, ["no_such_peg"])
    with pytest.raises(InvalidConfig, match="fixed to the world"):
        HandClearance(robot, ["SquareNut_main"])  # moves on a free joint
    clearance = HandClearance(robot, ["peg1"])
    with pytest.raises(InvalidTarget, match="unit quaternion"):
        clearance.set_poses({"peg1": (np.zeros(3), np.array([2.0, 0.0, 0.0, 0.0]))})
    q = np.array(scene.task.robot.init_qpos)
    data = mujoco.MjData(scene.model)
    data.qpos[robot.arm_qpos_adr] = q
    mujoco.mj_kinematics(scene.model, data)
    grip, _ = RobotIO(robot, data).grip_pose()
    clearance.set_poses({"peg1": (grip - np.array([0.0, 0.0, 0.05]), np.array([1.0, 0.0, 0.0, 0.0]))})  # up into the palm
    assert clearance.hit(q) == "peg1"
    clearance.set_poses({"peg1": (grip + np.array([0.0, 0.5, -0.1]), np.array([1.0, 0.0, 0.0, 0.0]))})
    assert clearance.hit(q) is None


@pytest.mark.slow
@pytest.mark.parametrize(("path", "seed", "nut"), [(D1, BLOCKED_D1, "RoundNut"), (D2, FAR_D2, "RoundNut")],
                         ids=["d1-blocked", "d2-far"])
def test_a_sample_straight_down_cannot_do_is_accepted_and_solved_leaning(tmp_path, d1, path, seed, nut) -> None:
    from mcap.reader import make_reader

    scene = load(path)
    _, robot, _ = d1
    data = mujoco.MjData(scene.model)
    scene.reset(data, 0)
    prims = MotionPrimitives(bind(scene.task.robot, scene.model), Workspace.for_robot(robot, data, 0.82))
    _, handle, center, goal, clearance = _sample(scene, bind(scene.task.robot, scene.model), seed, nut)
    with pytest.raises(TargetUnreachable):  # the sample the rejection test used to refuse
        choose_pick(prims, np.array(scene.task.robot.init_qpos), handle, center, scene.task.object(nut).grasp_offset_m,
                    goal, clearance, PickSearch(leans_rad=(0.0,)))
    config = RunConfig(scene=path, perception="oracle", episodes=1, seed=seed, workers=1, out_dir=tmp_path / "r",
                       log_process=False)
    e = run_episodes(config, progress=False, on_note=None)["episodes_list"][0]
    assert e["accepted"] and e["success"], e["failure"]
    with open(e["mcap"], "rb") as f:
        leans = {d["object"]: d["lean_deg"] for _, _, m in make_reader(f).iter_messages(topics=["/hsim/event"])
                 if (d := json.loads(m.data))["kind"] == "grasp" and d["success"]}
    assert leans[nut] != 0.0  # the loop, from what it saw, leaned too


def test_a_straight_trajectory_keeps_to_the_joint_space_line_and_a_time_synchronised_one_need_not() -> None:
    q0 = np.array([0.0, -0.9, 0.0, -2.67, 0.0, 1.9, 0.79])
    q1 = q0 + np.array([0.3, 0.25, -0.1, 0.4, 0.05, -0.35, 0.6])
    d = q1 - q0

    def off_line(traj):
        s = (traj.q_rad - q0) @ d / (d @ d)
        return float(np.max(np.linalg.norm(traj.q_rad - (q0 + s[:, None] * d), axis=1)))

    straight, timed = plan(q0, q1, straight=True), plan(q0, q1)
    assert off_line(straight) < 1e-6
    assert off_line(timed) > 1e-3
    np.testing.assert_allclose(straight.q_end, q1, atol=1e-9)
    cfg = TrajectoryConfig()  # and within every limit the time-synchronised plan keeps
    assert np.all(np.abs(straight.qd_rad_s) <= cfg.qd_limit_rad_s + 1e-9)
    assert np.all(np.abs(straight.qdd_rad_s2) <= cfg.qdd_limit_rad_s2 + 1e-9)
    assert np.max(np.sum(np.abs(straight.qd_rad_s), axis=1)) <= cfg.max_speed_sum_rad_s + 1e-9
    with pytest.raises(InvalidTarget, match="at rest"):
        plan(q0, q1, qd_start=np.full(7, 0.1), straight=True)


def test_the_pre_grasp_rises_over_the_pegs_tops(d1) -> None:
    scene, robot, prims = d1
    _, handle, center, goal, clearance = _sample(scene, robot, 10000, "SquareNut")
    assert clearance.top_z_m() == pytest.approx(0.95, abs=1e-6)  # the pegs' tops, from their geoms
    q0 = np.array(scene.task.robot.init_qpos)
    low = prims.plan_pick(q0, handle, center, 0.0075, goal.peg_top_world_m)
    high = prims.plan_pick(q0, handle, center, 0.0075, goal.peg_top_world_m, pre_grasp_min_z_m=1.0)
    np.testing.assert_allclose(high.p_grasp, low.p_grasp)
    data = mujoco.MjData(scene.model)
    for plan_, z in ((low, low.p_grasp[2] + prims.config.approach_height_m), (high, 1.0)):
        data.qpos[robot.arm_qpos_adr] = plan_.q_pre
        mujoco.mj_kinematics(scene.model, data)
        assert RobotIO(robot, data).grip_pose()[0][2] == pytest.approx(z, abs=2e-3)
