"""Faults in the loop (hsim.world.faults): the models at their levels, the loop's reactions, and nothing when off."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import mujoco
import numpy as np
import pytest

from hsim.errors import InvalidConfig
from hsim.world.faults import (FAULTS, STREAM_TAG, Actuation, EpisodeFaults, FaultSpec, depth_hole_mask, fault_spec, finger_geom_ids,
                         noisy_rgb)
from hsim.log.reader import read_episode
from hsim.loop import RunConfig, run_episodes
from hsim.scene import load
from perception.geometry.camera import sample_depth
from tests.conftest import NUT_SCENE


@pytest.mark.parametrize("kwargs", [{"image_noise_sigma": -0.1}, {"frame_drop_rate": 1.0},
                                    {"depth_hole_fraction": math.nan}, {"torque_noise_fraction": math.inf},
                                    {"actuation_delay_steps": 1.5}, {"push_window_s": (5.0, 1.0)},
                                    {"finger_friction_scale": 0.0}, {"push_duration_s": 0.0},
                                    {"place_offset_m": -0.001}])
def test_fault_levels_are_validated(kwargs) -> None:
    with pytest.raises(InvalidConfig):
        FaultSpec(**kwargs)


def test_named_faults_combine_and_unknown_names_are_refused() -> None:
    both = fault_spec(["camera", "friction"])
    assert both.image_noise_sigma == FAULTS["camera"].image_noise_sigma
    assert both.finger_friction_scale == 0.5 and both.frame_drop_rate == 0.1
    assert not fault_spec([]).any and both.any
    with pytest.raises(InvalidConfig, match="unknown fault"):
        fault_spec(["gremlins"])
    r = subprocess.run([sys.executable, "-m", "hsim", "run", str(NUT_SCENE), "--faults", "gremlins"],
                       capture_output=True, text=True)
    assert r.returncode == 2 and "Traceback" not in r.stderr


def test_image_noise_has_its_sigma_and_is_seeded() -> None:
    rgb = np.full((64, 64, 3), 128, np.uint8)
    a = noisy_rgb(rgb, 5 / 255, np.random.default_rng(1))
    b = noisy_rgb(rgb, 5 / 255, np.random.default_rng(1))
    assert np.array_equal(a, b) and a.dtype == np.uint8
    assert 4.7 < float(np.std(a.astype(float))) < 5.3
    assert abs(float(np.mean(a)) - 128) < 0.2
    assert noisy_rgb(np.full((8, 8, 3), 255, np.uint8), 0.5, np.random.default_rng(0)).max() == 255  # clipped


def test_depth_holes_cover_their_fraction_in_blobs() -> None:
    m = depth_hole_mask((128, 128), 0.02, np.random.default_rng(3))
    frac = m.mean()
    assert 0.02 <= frac < 0.03
    n_blobs, _ = __import__("cv2").connectedComponents(m.astype(np.uint8))
    assert (n_blobs - 1) < m.sum() / 2  # blobs, not single pixels
    assert not depth_hole_mask((32, 32), 0.0, np.random.default_rng(0)).any()


def test_back_projection_reads_around_a_depth_hole() -> None:
    depth = np.full((20, 20), 1.25)
    depth[9:12, 9:12] = 0.0  # a 3x3 hole
    d = sample_depth(depth, np.array([[10.0, 10.0], [10.4, 9.6], [3.0, 3.0]]))
    assert np.allclose(d, 1.25)
    empty = np.zeros((20, 20))
    assert np.isnan(sample_depth(empty, np.array([[10.0, 10.0]]))).all()
    plane = 1.0 + 0.01 * np.arange(20)[None, :] * np.ones((20, 1))
    clean = sample_depth(plane, np.array([[7.3, 5.5]]))
    holed = plane.copy()
    holed[5, 7] = 0.0
    assert abs(sample_depth(holed, np.array([[7.3, 5.5]]))[0] - clean[0]) <= 0.011  # a neighbour's depth


def test_actuation_is_one_step_late_and_noisy() -> None:
    late = Actuation(0.0, 1, np.random.default_rng(0), initial_tau=np.zeros(3))
    assert np.array_equal(late(np.ones(3)), np.zeros(3))
    assert np.array_equal(late(2 * np.ones(3)), np.ones(3))
    noisy = Actuation(0.05, 0, np.random.default_rng(0), initial_tau=np.zeros(3))
    ratios = np.array([noisy(np.ones(3)) for _ in range(4000)]).ravel()
    assert 0.045 < ratios.std() < 0.055 and abs(ratios.mean() - 1) < 0.005


def test_friction_is_halved_for_the_episode_and_restored() -> None:
    scene = load(NUT_SCENE)
    model = scene.model
    geoms = finger_geom_ids(model, scene.task.robot.finger_bodies)
    assert geoms, "the finger bodies have colliding geoms"
    before = model.geom_friction[:, 0].copy()
    faults = EpisodeFaults(FAULTS["friction"], 1, model, geoms, [])
    with faults.applied():
        assert np.allclose(model.geom_friction[geoms, 0], 0.5 * before[geoms])
        others = np.setdiff1d(np.arange(model.ngeom), geoms)
        assert np.array_equal(model.geom_friction[others, 0], before[others])
    assert np.array_equal(model.geom_friction[:, 0], before)


def test_the_push_is_drawn_per_seed_and_has_its_impulse() -> None:
    scene = load(NUT_SCENE)
    bodies = [(o.body, scene.body_id(o.body)) for o in scene.task.objects]
    a = EpisodeFaults(FAULTS["push"], 7, scene.model, [], bodies).push
    b = EpisodeFaults(FAULTS["push"], 7, scene.model, [], bodies).push
    c = EpisodeFaults(FAULTS["push"], 8, scene.model, [], bodies).push
    assert a.t_start_s == b.t_start_s and np.array_equal(a.force_world_N, b.force_world_N)
    assert (a.t_start_s, a.body) != (c.t_start_s, c.body) or not np.array_equal(a.force_world_N, c.force_world_N)
    assert 3.0 <= a.t_start_s <= 15.0 and a.force_world_N[2] == 0.0
    assert np.linalg.norm(a.force_world_N) * a.duration_s == pytest.approx(0.5)
    # applied through the step hook for its duration, then removed
    data = mujoco.MjData(scene.model)
    faults = EpisodeFaults(FAULTS["nudge"], 7, scene.model, [], bodies)
    p = faults.push
    data.time = p.t_start_s
    assert faults.step(data) == "push" and np.allclose(data.xfrc_applied[p.body_id, :3], p.force_world_N)
    data.time = p.t_start_s + p.duration_s
    faults.step(data)
    assert not data.xfrc_applied.any() and faults.pushed


def test_the_offset_moves_each_places_targets_3_mm_together_in_a_drawn_direction() -> None:
    from hsim.world.targets import Targets3D

    model = load(NUT_SCENE).model
    targets = Targets3D(("peg_top", "peg_corner"), np.array([[0.23, 0.10, 0.90], [0.25, 0.10, 0.90]]),
                        np.array([True, True]))
    a, b, c = (EpisodeFaults(FAULTS["offset"], seed, model, [], []) for seed in (7, 7, 8))
    first = a.place_targets(targets)
    moved = first.pos_world_m - targets.pos_world_m
    assert np.allclose(moved[0], moved[1]) and np.all(moved[:, 2] == 0.0)  # one shift: the yaw is kept
    assert np.linalg.norm(moved[0]) == pytest.approx(0.003)
    assert np.array_equal(b.place_targets(targets).pos_world_m, first.pos_world_m)  # seeded
    assert not np.allclose(c.place_targets(targets).pos_world_m, first.pos_world_m)
    assert not np.allclose(a.place_targets(targets).pos_world_m, first.pos_world_m)  # drawn again per place
    assert first.names == targets.names and np.array_equal(first.valid, targets.valid)
    assert EpisodeFaults(FaultSpec(), 7, model, [], []).place_targets(targets) is targets


@pytest.mark.slow
def test_under_the_offset_each_place_aims_3_mm_from_what_perception_saw(tmp_path) -> None:
    """The loop moves a place's targets (not a pick's) after they are logged as perceived: each place primitive's
    target in the log is its decision's back-projected peg top, 3 mm off horizontally; the drop still solves."""
    config = RunConfig(scene=NUT_SCENE, perception="oracle", episodes=1, seed=10001, out_dir=tmp_path,
                       faults=("offset",), image_rate_hz=0.5, state_rate_hz=5.0, log_process=False)
    assert run_episodes(config, progress=False)["successes"] == 1
    log = read_episode(tmp_path / "episode_10001.mcap", decode_images=False)
    starts = [e for e in log.events if e.message.kind.value == "primitive_start" and e.message.target_world_m]
    aimed = {"pick": [], "place": []}
    for start in starts:  # each aimed primitive against the decision it acts on (the last one before it)
        decision = max((d for d in log.decisions if d.t_s <= start.t_s), key=lambda d: d.t_s).message
        moved = np.array(start.message.target_world_m) - np.array(decision.target_world_m[decision.labels[0]])
        aimed[start.message.primitive].append(moved)
    assert len(aimed["pick"]) == len(aimed["place"]) == 2
    assert all(np.array_equal(m, np.zeros(3)) for m in aimed["pick"])  # a pick aims where perception saw
    for m in aimed["place"]:
        assert np.linalg.norm(m[:2]) == pytest.approx(0.003, abs=1e-6) and abs(m[2]) < 1e-9


@pytest.mark.slow
@pytest.mark.parametrize("perception", ["oracle", "seanet"])
@pytest.mark.parametrize("fault", ["camera", "depth", "actuation", "nudge", "friction"])
def test_the_loop_solves_an_episode_under_each_fault(tmp_path, fault, perception) -> None:
    """One seeded episode per fault and perception (SEA Net: the shipped checkpoint): no exception, the
    fault's events in the log, the task solved."""
    config = RunConfig(scene=NUT_SCENE, perception=perception, episodes=1, seed=10000, out_dir=tmp_path / fault,
                       faults=(fault,), image_rate_hz=0.5, state_rate_hz=10.0, log_process=False)
    summary = run_episodes(config, progress=False)
    entry = summary["episodes_list"][0]
    assert entry["success"], entry["failure"]
    assert summary["config"]["faults"] == [fault]
    log = read_episode(tmp_path / fault / "episode_10000.mcap")
    kinds = [e.kind.value for e in log.events]
    if fault == "camera":  # every frame asked for is one draw of the episode's frame stream; the drops are logged
        drops = kinds.count("frame_dropped")
        draws = np.random.default_rng([10000, STREAM_TAG, 1]).random(len(log.decisions) + drops)
        assert int((draws < FAULTS["camera"].frame_drop_rate).sum()) == drops and draws[-1] >= 0.1
    if fault == "nudge":
        assert "push" in kinds
    json.dumps(summary)  # summary stays plain JSON
