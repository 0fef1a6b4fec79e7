"""ruckig trajectories: the (scaled) datasheet limits hold on the samples and the goal is reached."""

from __future__ import annotations

import numpy as np
import pytest

from controllers import (
    PANDA_QD_MAX_RAD_S,
    PANDA_QDD_MAX_RAD_S2,
    InvalidConfig,
    InvalidTarget,
    TrajectoryConfig,
    plan,
    plan_chain,
)

Q_MIN = np.array([-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973])
Q_MAX = np.array([2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973])


def _random_q(rng):
    return rng.uniform(Q_MIN + 0.05, Q_MAX - 0.05)


@pytest.mark.parametrize("scale", [0.3, 0.5, 1.0])
def test_limits_respected_and_goal_reached(scale):
    cfg = TrajectoryConfig(velocity_scale=scale, acceleration_scale=scale, jerk_scale=scale, rate_hz=100.0)
    rng = np.random.default_rng(int(scale * 10))
    for _ in range(20):
        q0, q1 = _random_q(rng), _random_q(rng)
        tr = plan(q0, q1, cfg)
        assert tr.q_rad.shape == (len(tr.t_s), 7)
        np.testing.assert_allclose(tr.q_rad[0], q0, atol=1e-9)
        np.testing.assert_allclose(tr.q_end, q1, atol=1e-9)
        np.testing.assert_allclose(tr.qd_rad_s[-1], 0.0, atol=1e-9)
        assert np.all(np.abs(tr.qd_rad_s) <= cfg.qd_limit_rad_s * (1 + 1e-6) + 1e-9)
        assert np.all(np.abs(tr.qdd_rad_s2) <= cfg.qdd_limit_rad_s2 * (1 + 1e-6) + 1e-9)
        assert np.all(cfg.qd_limit_rad_s <= np.array(PANDA_QD_MAX_RAD_S) + 1e-12)
        # Rest-to-rest motions stay between their end points, hence inside the joint ranges.
        assert np.all(tr.q_rad >= np.minimum(q0, q1) - 1e-9) and np.all(tr.q_rad <= np.maximum(q0, q1) + 1e-9)
        # Sampled at the control rate; finite differences agree with the sampled velocity.
        dt = np.diff(tr.t_s)
        assert np.all(dt[:-1] == pytest.approx(0.01))
        fd = np.diff(tr.q_rad[:-1], axis=0) / 0.01
        mid = 0.5 * (tr.qd_rad_s[1:-1] + tr.qd_rad_s[:-2])
        assert np.max(np.abs(fd - mid)) < 0.01 * np.max(cfg.qdd_limit_rad_s2)
        assert tr.plan_wall_s < 0.05


def test_time_optimal_single_joint_duration():
    """A long single-joint move cruises at v_max: duration ~ d / v + v / a + a / j."""
    cfg = TrajectoryConfig(velocity_scale=1.0, acceleration_scale=1.0, jerk_scale=1.0, max_speed_sum_rad_s=None)
    q0 = np.zeros(7)
    q1 = q0.copy()
    q1[0] = 2.0
    tr = plan(q0, q1, cfg)
    v, a, j = PANDA_QD_MAX_RAD_S[0], PANDA_QDD_MAX_RAD_S2[0], 7500.0
    assert tr.duration_s == pytest.approx(2.0 / v + v / a + a / j, rel=1e-6)


def test_chain_starts_each_segment_at_previous_end():
    rng = np.random.default_rng(3)
    qs = [_random_q(rng) for _ in range(4)]
    segs = plan_chain(qs)
    assert len(segs) == 3
    for seg, q_next in zip(segs, qs[1:]):
        np.testing.assert_allclose(seg.q_end, q_next, atol=1e-9)
    for a, b in zip(segs, segs[1:]):
        np.testing.assert_allclose(b.q_rad[0], a.q_end, atol=1e-12)


def test_zero_motion_and_bad_inputs():
    tr = plan(np.zeros(7), np.zeros(7))
    assert tr.duration_s == 0.0 and len(tr.t_s) == 1
    with pytest.raises(InvalidTarget):
        plan(np.zeros(7), np.full(7, np.nan))
    with pytest.raises(InvalidTarget):
        plan(np.zeros(6), np.zeros(7))
    with pytest.raises(InvalidConfig, match="velocity_scale"):
        TrajectoryConfig(velocity_scale=0.0)
    with pytest.raises(InvalidConfig, match="rate_hz"):
        TrajectoryConfig(rate_hz=-1.0)
