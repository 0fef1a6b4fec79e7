"""Pick / place primitives on the nut assembly scene.

Keypoints are read from the scene's keypoint sites here (the test stands in for
perception); the object's pose is read only to judge the outcome.
"""

from __future__ import annotations

import dataclasses
import math

import mujoco
import numpy as np
import pytest

from controllers import RobotConfig, RobotIO, Workspace, bind
from controllers.primitives import MotionPrimitives, R_world_grip_topdown, grasp_point_world_m, grip_yaw_rad, wrap_pi

NUTS = {"SquareNut": ("peg1", 0.0075), "RoundNut": ("peg2", 0.0095)}


@pytest.fixture(scope="module")
def env(nut_scene):
    model = nut_scene.model
    robot = bind(RobotConfig.from_mapping(dataclasses.asdict(nut_scene.task.robot)), model)
    data = mujoco.MjData(model)
    nut_scene.reset(data, 0)
    prims = MotionPrimitives(robot, Workspace.for_robot(robot, data, nut_scene.task.table_top_z_m))
    return nut_scene, robot, data, prims


def _kp(model, data, nut):
    handle = data.site_xpos[model.site(f"{nut}_handle_site").id].copy()
    center = data.site_xpos[model.site(f"{nut}_center_site").id].copy()
    peg = data.xpos[model.body(NUTS[nut][0]).id] + np.array([0.0, 0.0, 0.1])
    return handle, center, peg


def _nut_pos(model, data, nut):
    return data.xpos[model.body(f"{nut}_main").id].copy()


@pytest.mark.parametrize("nut", ["SquareNut", "RoundNut"])
@pytest.mark.parametrize("seed", [3, 7])
def test_pick_lifts_the_nut(env, nut, seed):
    scene, robot, data, prims = env
    model = scene.model
    scene.reset(data, seed)
    handle, center, peg = _kp(model, data, nut)
    z0 = _nut_pos(model, data, nut)[2]
    res = prims.pick(RobotIO(robot, data), handle, center, NUTS[nut][1],
                     place_hint_world_m=peg)
    assert res.success, res.failure
    assert _nut_pos(model, data, nut)[2] > z0 + 0.1
    assert res.grasp is not None and 0.006 < res.grasp.opening_m < 0.07
    # The record is the perceived centre in the hand frame: it maps back onto the keypoint.
    p, R = RobotIO(robot, data).grip_pose()
    assert np.linalg.norm((p + R @ res.grasp.center_grip_m)[:2] - _nut_pos(model, data, nut)[:2]) < 0.01
    assert all(r.converged and r.position_error_m < 2e-3 and r.rotation_error_deg < 1.0 for r in res.ik)
    assert len(res.ruckig_wall_s) == len(res.segment_durations_s) >= 3
    assert res.tracking.min_limit_margin_rad > 0 and res.sim_s > 0
    assert np.all(np.isfinite(data.qpos))


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 5])
def test_pick_and_place_both_nuts_meets_robosuite_rule(env, seed):
    scene, robot, data, prims = env
    model = scene.model
    scene.reset(data, seed)
    for nut, (peg_name, offset) in NUTS.items():
        handle, center, peg = _kp(model, data, nut)
        pick = prims.pick(RobotIO(robot, data), handle, center, offset,
                     place_hint_world_m=peg)
        assert pick.success, pick.failure
        place = prims.place(RobotIO(robot, data), peg, pick.grasp)
        assert place.success, place.failure
        p = _nut_pos(model, data, nut)
        q = data.xpos[model.body(peg_name).id]
        d = np.linalg.norm(data.site_xpos[robot.grip_site_id] - p)
        assert abs(p[0] - q[0]) < 0.03 and abs(p[1] - q[1]) < 0.03 and p[2] < 0.87
        assert 1 - math.tanh(10 * d) < 0.6
        assert place.tracking.clipped_steps == 0 or place.tracking.max_torque_ratio < 2.0


def test_missed_grasp_is_reported_and_reopens(env):
    scene, robot, data, prims = env
    model = scene.model
    scene.reset(data, 1)
    handle, center, _peg = _kp(model, data, "SquareNut")
    # Keypoints shifted 12 cm sideways onto bare table: the fingers close on nothing.
    shift = np.array([0.0, 0.12, 0.0])
    res = prims.pick(RobotIO(robot, data), handle + shift, center + shift, 0.0075)
    assert not res.success and res.failure_kind == "GraspFailed"
    assert not res.grasp_state.grasped and res.grasp_state.opening_m < prims.grasp_config.min_opening_m  # closed fully
    assert np.sum(np.abs(data.qpos[robot.gripper_qpos_adr])) > 0.06  # reopened
    p, _R = RobotIO(robot, data).grip_pose()
    assert p[2] > handle[2] + 0.08  # back up at the pre-grasp height


@pytest.mark.parametrize("handle, kind", [
    ([math.nan, 0.1, 0.83], "InvalidTarget"),
    ([-0.1, 0.1, 0.70], "InvalidTarget"),       # below the table
    ([2.0, 0.1, 0.83], "InvalidTarget"),        # outside the workspace
    ([0.36, 0.0, 0.83], "TargetUnreachable"),   # inside the sanity sphere, beyond the arm's reach
])
def test_nonsense_pick_targets_fail_with_a_reason(env, handle, kind):
    scene, robot, data, prims = env
    scene.reset(data, 2)
    q0 = RobotIO(robot, data).arm_q_rad()
    h = np.array(handle)
    res = prims.pick(RobotIO(robot, data), h, h - np.array([0.05, 0.0, 0.0]), 0.0075)
    assert not res.success and res.failure_kind == kind and res.failure
    np.testing.assert_allclose(RobotIO(robot, data).arm_q_rad(), q0, atol=1e-3)  # nothing moved


def test_place_rejects_nan_peg_and_missing_grasp(env):
    scene, robot, data, prims = env
    scene.reset(data, 2)
    res = prims.place(RobotIO(robot, data), np.array([math.nan, 0.0, 0.95]), None)
    assert not res.success and res.failure_kind == "InvalidTarget"


def test_hook_abort_is_a_recorded_failure(env):
    scene, robot, data, prims = env
    model = scene.model
    scene.reset(data, 4)
    handle, center, _ = _kp(model, data, "RoundNut")
    t_limit = data.time + 0.5
    res = prims.pick(RobotIO(robot, data), handle, center, 0.0095, hook=lambda io: io.time_s < t_limit)
    assert not res.success and res.failure_kind == "TrackingAborted"
    assert data.time == pytest.approx(t_limit, abs=0.011)


def test_move_to_joints(env):
    scene, robot, data, prims = env
    scene.reset(data, 0)
    q = robot.init_qpos.copy()
    q[0] += 0.3
    res = prims.move_to_joints(RobotIO(robot, data), q)
    assert res.success and np.max(np.abs(RobotIO(robot, data).arm_q_rad() - q)) < 3e-3
    bad = prims.move_to_joints(RobotIO(robot, data), q + 10.0)
    assert not bad.success and bad.failure_kind == "InvalidTarget"


def test_topdown_frame_maths():
    for yaw in np.linspace(-3.0, 3.0, 7):
        R = R_world_grip_topdown(yaw)
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
        assert np.linalg.det(R) == pytest.approx(1.0)
        np.testing.assert_allclose(R[:, 2], [0, 0, -1])
        assert wrap_pi(grip_yaw_rad(R) - yaw) == pytest.approx(0.0, abs=1e-12)
    p, u = grasp_point_world_m(np.array([1.0, 0.0, 0.5]), np.array([0.0, 0.0, 0.4]), 0.1)
    np.testing.assert_allclose(p, [1.1, 0.0, 0.5])
    np.testing.assert_allclose(u, [1.0, 0.0, 0.0])
