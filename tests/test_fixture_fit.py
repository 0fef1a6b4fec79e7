"""Fixture tops fitted to rendered depth: each peg's centre and the square peg's yaw, and which peg is which."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hsim.loop import RunConfig
from hsim.loop.episode import Episode, Resources
from hsim.world.placement import sample_placement
from hsim.scene import load
from perception.geometry.fixture_fit import TopFit, TopShape, assign_tops, fit_top, merge_candidates

from .conftest import NUT_SCENE, REPO

D2 = REPO / "scenes" / "nut_assembly_d2.xml"


@pytest.fixture(scope="module")
def d2_frames(tmp_path_factory):
    """The first camera frame of 12 D2 evaluation seeds, with each seed's peg placement."""
    config = RunConfig(scene=D2, perception="oracle", episodes=1, seed=0, log=False,
                       out_dir=tmp_path_factory.mktemp("frames"), overwrite=True)
    res = Resources(config)
    frames = []
    for seed in range(10000, 10012):
        ep = Episode(config, res, seed)
        assert ep.begin() is None
        obs, _ = ep.look(False)
        frames.append((obs, sample_placement(res.scene.task, seed)))
    return res.scene.task, frames


def test_the_wide_scene_knows_its_pegs_top_faces() -> None:
    task = load(D2).task
    tops = {task.keypoint_names[t.center]: t for t in task.fixture_tops}
    assert set(tops) == {"peg1_top", "peg2_top"}
    assert tops["peg1_top"].shape == TopShape("box", 0.016, 0.95)
    assert tops["peg2_top"].shape == TopShape("disc", 0.02, 0.95)
    (corner, offset), = tops["peg1_top"].on_face
    assert task.keypoint_names[corner] == "peg1_corner" and offset == pytest.approx((0.016, 0.016))
    assert load(NUT_SCENE).task.fixture_tops == ()  # no fixtures placed: nothing fitted


def test_each_peg_is_found_where_it_stands_and_the_square_one_turned_as_it_is(d2_frames) -> None:
    task, frames = d2_frames
    shapes = {task.keypoints[t.center].body: t.shape for t in task.fixture_tops}
    rng = np.random.default_rng(0)
    for obs, placement in frames:
        for peg, (xy, yaw) in placement.fixtures.items():
            guess = np.r_[xy + rng.uniform(-0.005, 0.005, 2), 0.95]  # a network's read-out, a pixel off
            fit = fit_top(obs.depth_m, obs.camera, guess, shapes[peg])
            assert np.linalg.norm(fit.center_xy_m - xy) < 0.003
            if shapes[peg].kind == "box":
                err = (fit.yaw_rad - yaw + math.pi / 4) % (math.pi / 2) - math.pi / 4
                assert abs(math.degrees(err)) < 5.0, (peg, math.degrees(yaw), math.degrees(fit.yaw_rad))
            # the other peg's shape fits this one worse: the pegs are told apart by their faces
            other = next(s for p, s in shapes.items() if p != peg)
            assert fit_top(obs.depth_m, obs.camera, guess, other).score < fit.score


def test_swapped_candidates_are_given_back_to_their_pegs(d2_frames) -> None:
    task, frames = d2_frames
    tops = task.fixture_tops
    for obs, placement in frames[:4]:
        at = {task.keypoints[t.center].body: placement.fixtures[task.keypoints[t.center].body][0] for t in tops}
        # candidates listed the wrong way round (the round peg first), plus a point on the bare table
        cands = [at["peg2"], at["peg1"], np.array([0.3, -0.3])]
        fits = [[fit_top(obs.depth_m, obs.camera, np.r_[c, t.shape.z_m], t.shape) for c in cands] for t in tops]
        assert assign_tops(fits) == (1, 0)
        assert max(row[2].score for row in fits) < 0.05  # nothing there


def test_a_candidate_with_no_face_scores_zero_and_assignment_needs_distinct_candidates(d2_frames) -> None:
    _task, frames = d2_frames
    obs, _ = frames[0]
    off_table = fit_top(obs.depth_m, obs.camera, np.array([0.0, 0.6, 0.95]), TopShape("box", 0.016, 0.95))
    assert off_table.score == 0.0
    one = TopFit(np.zeros(2), 0.0, 0.9)
    two = TopFit(np.zeros(2), 0.0, 0.8)
    # both fixtures fit candidate 0 best; the sum puts the surer one there
    assert assign_tops([[one, TopFit(np.zeros(2), 0.0, 0.1)], [two, TopFit(np.zeros(2), 0.0, 0.7)]]) == (0, 1)
    merged = merge_candidates(np.array([[0.0, 0.0], [0.01, 0.0], [0.1, 0.0], [np.nan, 0.0]]), 0.015)
    np.testing.assert_allclose(merged, [[0.0, 0.0], [0.1, 0.0]])
    with pytest.raises(ValueError):
        TopShape("cone", 0.01, 0.9)


def test_sea_net_decisions_put_each_peg_keypoint_on_its_own_peg(d2_frames) -> None:
    """The default D2 checkpoint's decisions, first frames of 12 seeds: the peg keypoints on their pegs."""
    from hsim.policies.registry import load_policy

    task, frames = d2_frames
    policy = load_policy("seanet", None, task, num_threads=1).for_episode(None)  # one policy for every episode
    names = task.keypoint_names
    for obs, placement in frames:
        world = policy.decide(obs).keypoints_world_m
        for t in task.fixture_tops:
            peg = task.keypoints[t.center].body
            xy, yaw = placement.fixtures[peg]
            assert np.linalg.norm(world[t.center][:2] - xy) < 0.003, (names[t.center], world[t.center], xy)
            for k, offset in t.on_face:  # the corner: one of the face's four, where the peg is turned
                d = world[k][:2] - xy
                err = (math.atan2(d[1], d[0]) - math.atan2(offset[1], offset[0]) - yaw + math.pi / 4) % (math.pi / 2)
                assert abs(math.degrees(err - math.pi / 4)) < 5.0
