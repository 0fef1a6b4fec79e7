"""IK of the Panda grip site: convergence on reachable poses, typed failures otherwise."""

from __future__ import annotations

import dataclasses
import math
import time

import mujoco
import numpy as np
import pytest

from controllers import IKConfig, IKSolver, InvalidConfig, InvalidTarget, RobotConfig, TargetUnreachable, Workspace, bind
from controllers.ik import rotation_angle_deg

TABLE_Z_M = 0.82


@pytest.fixture(scope="module")
def robot(nut_scene):
    return bind(RobotConfig.from_mapping(dataclasses.asdict(nut_scene.task.robot)), nut_scene.model)


@pytest.fixture(scope="module")
def solver(nut_scene, robot):
    data = mujoco.MjData(nut_scene.model)
    nut_scene.reset(data, 0)
    return IKSolver(robot, workspace=Workspace.for_robot(robot, data, TABLE_Z_M))


def _random_reachable(robot, solver, rng, n):
    """Poses from FK of random configurations in the joint ranges, above the table."""
    out = []
    while len(out) < n:
        q = np.clip(robot.init_qpos + rng.uniform(-1.0, 1.0, robot.n_arm),
                    robot.arm_q_min_rad + 0.05, robot.arm_q_max_rad - 0.05)
        p, R = solver.forward(q)
        if p[2] > TABLE_Z_M + 0.03:
            out.append((q, p, R))
    return out


def _mujoco_grip_pose(model, robot, q):
    """The grip site's pose at arm configuration ``q`` by MuJoCo's own forward kinematics (not mink's)."""
    data = mujoco.MjData(model)
    data.qpos[:] = model.qpos0
    data.qpos[robot.arm_qpos_adr] = q
    mujoco.mj_kinematics(model, data)
    return data.site_xpos[robot.grip_site_id].copy(), data.site_xmat[robot.grip_site_id].reshape(3, 3).copy()


def test_converges_on_random_reachable_poses(robot, solver, nut_scene, monkeypatch):
    import controllers.ik as ik_module

    calls = []
    solve_ik = ik_module.mink.solve_ik
    monkeypatch.setattr(ik_module.mink, "solve_ik", lambda *a, **k: calls.append(1) or solve_ik(*a, **k))
    cfg = solver.config
    p0, _ = _mujoco_grip_pose(nut_scene.model, robot, robot.init_qpos)
    rng = np.random.default_rng(0)
    for _q, p, R in _random_reachable(robot, solver, rng, 40):
        calls.clear()
        t0 = time.perf_counter()
        res = solver.solve(p, R, robot.init_qpos)
        elapsed_s = time.perf_counter() - t0
        assert res.converged
        # The reported residual is the true one, and within the bar (2 mm, 1 deg).
        p_ik, R_ik = solver.forward(res.q)
        assert np.linalg.norm(p_ik - p) == pytest.approx(res.position_error_m, abs=1e-9)
        assert np.linalg.norm(p_ik - p) < 2e-3
        assert rotation_angle_deg(R_ik, R) < 1.0
        assert robot.within_limits(res.q)
        # MuJoCo's own forward kinematics of the answer: within the configured tolerances, as reported.
        p_mj, R_mj = _mujoco_grip_pose(nut_scene.model, robot, res.q)
        assert np.linalg.norm(p_mj - p) <= cfg.position_tol_m
        assert rotation_angle_deg(R_mj, R) <= cfg.rotation_tol_deg
        assert np.linalg.norm(p_mj - p) == pytest.approx(res.position_error_m, abs=1e-9)
        assert rotation_angle_deg(R_mj, R) == pytest.approx(res.rotation_error_deg, abs=1e-6)
        # The seed is not the answer (the target is cm away), so it took iterations: one QP solve each.
        assert np.linalg.norm(p - p0) > 10 * cfg.position_tol_m
        assert 1 <= res.iterations <= cfg.max_iters and res.iterations == len(calls)
        assert 0 < res.wall_s <= elapsed_s


def test_only_arm_moves(robot, solver, nut_scene):
    rng = np.random.default_rng(1)
    (_q, p, R), = _random_reachable(robot, solver, rng, 1)
    res = solver.solve(p, R, robot.init_qpos)
    assert res.q.shape == (robot.n_arm,)
    q_full = solver._configuration.data.qpos
    others = np.setdiff1d(np.arange(nut_scene.model.nq), robot.arm_qpos_adr)
    np.testing.assert_array_equal(q_full[others], nut_scene.model.qpos0[others])


def test_unreachable_target_raises_with_residual(robot, solver):
    base = np.array(solver.workspace.center_world_m)
    R = np.diag([1.0, -1.0, -1.0])
    far = base + np.array([1.0, 0.0, -0.1])  # 1 m from the shoulder: inside the sanity sphere, out of reach
    with pytest.raises(TargetUnreachable, match=r"residual \d+\.\d mm"):
        solver.solve(far, R, robot.init_qpos)
    res = solver.solve(far, R, robot.init_qpos, raise_on_failure=False)
    assert not res.converged and res.position_error_m > 0.05


@pytest.mark.parametrize("pos", [
    [math.nan, 0.0, 1.0],
    [0.0, math.inf, 1.0],
    [-0.1, 0.0, TABLE_Z_M - 0.01],   # below the table
    [3.0, 0.0, 1.0],                 # outside the workspace
])
def test_nonsense_targets_are_invalid(robot, solver, pos):
    with pytest.raises(InvalidTarget):
        solver.solve(np.array(pos), np.eye(3), robot.init_qpos)


def test_bad_rotation_is_invalid(robot, solver):
    with pytest.raises(InvalidTarget, match="rotation"):
        solver.solve(np.array([0.0, 0.0, 1.0]), 2.0 * np.eye(3), robot.init_qpos)


def test_config_validation():
    with pytest.raises(InvalidConfig, match="position_tol_m"):
        IKConfig(position_tol_m=-1.0)
    with pytest.raises(InvalidConfig, match="max_iters"):
        IKConfig(max_iters=0)
    with pytest.raises(InvalidConfig, match="max_radius_m"):
        Workspace((0.0, 0.0, 0.0), -1.0, 0.8)


def test_robot_config_validation(nut_scene):
    d = dataclasses.asdict(nut_scene.task.robot)
    with pytest.raises(InvalidConfig, match="init_qpos"):
        RobotConfig.from_mapping({**d, "init_qpos": [0.0] * 3})
    with pytest.raises(InvalidConfig, match="no_such_site"):
        bind(RobotConfig.from_mapping({**d, "grip_site": "no_such_site"}), nut_scene.model)
