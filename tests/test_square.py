"""MimicGen's Square (D0, D1, D2): one square nut and the square peg, MimicGen's reset ranges, robosuite's referee.

MimicGen's ``Square_D0`` is robosuite's ``NutAssemblySquare`` (the round nut parked off the table); ``Square_D1``
moves the square peg within x [-0.1, 0.3], y +-0.2 and the nut within x +-0.115, y +-0.255, and moves the round
peg off the table; ``Square_D2`` draws nut and peg within +-0.25 and turns the peg 0-90 degrees.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from hsim.loop import RunConfig, run_episodes
from hsim.scene import load
from hsim.world.placement import sample_placement
from hsim.world.truth import task_success

from .conftest import REPO

SQUARE = {level: REPO / "scenes" / f"square_{level}.xml" for level in ("d0", "d1", "d2")}
#: MimicGen's ranges, world metres: (nut x, nut y, peg x, peg y, peg yaw) per level; None: the peg stays put.
RANGES = {
    "d0": ((-0.115, -0.11), (0.11, 0.225), None, None, None),
    "d1": ((-0.115, 0.115), (-0.255, 0.255), (-0.1, 0.3), (-0.2, 0.2), (0.0, 0.0)),
    "d2": ((-0.25, 0.25), (-0.25, 0.25), (-0.25, 0.25), (-0.25, 0.25), (0.0, math.pi / 2)),
}


@pytest.fixture(scope="module")
def scenes():
    return {level: load(path) for level, path in SQUARE.items()}


@pytest.mark.parametrize("level", SQUARE)
def test_one_square_nut_on_the_table_and_the_round_peg_where_mimicgen_puts_it(scenes, level) -> None:
    scene = scenes[level]
    task = scene.task
    assert [o.name for o in task.objects] == ["SquareNut"]
    assert [(s.primitive, s.object) for s in task.subtasks] == [("pick", "SquareNut"), ("place", "SquareNut")]
    assert task.success.pairs == (("SquareNut", "peg1"),)
    data = mujoco.MjData(scene.model)
    scene.reset(data, 10000)
    mujoco.mj_forward(scene.model, data)
    assert np.linalg.norm(data.body("RoundNut_main").xpos) > 5.0  # robosuite's NutAssemblySquare parks it
    peg2 = data.body("peg2").xpos
    if level == "d0":
        np.testing.assert_allclose(peg2, [0.23, -0.1, 0.85])  # robosuite's PegsArena
        np.testing.assert_allclose(data.body("peg1").xpos, [0.23, 0.1, 0.85])
    else:
        assert peg2[0] == -10.0  # MimicGen moves it out of the scene


@pytest.mark.parametrize("level", SQUARE)
def test_resets_stay_in_mimicgens_ranges_and_keep_the_nut_off_the_peg(scenes, level) -> None:
    task = scenes[level].task
    (nx, ny, px, py, pyaw) = RANGES[level]
    nut_yaws, peg_xy = [], []
    nut_r = task.objects[0].placement.horizontal_radius_m
    for seed in range(300):
        placed = sample_placement(task, seed)
        pos, quat = placed.objects["SquareNut"]
        assert nx[0] <= pos[0] <= nx[1] and ny[0] <= pos[1] <= ny[1], (seed, pos)
        nut_yaws.append(2 * math.atan2(quat[3], quat[0]))
        if px is None:
            assert not placed.fixtures
            continue
        xy, yaw = placed.fixtures["peg1"]
        assert px[0] <= xy[0] <= px[1] and py[0] <= xy[1] <= py[1] and pyaw[0] <= yaw <= pyaw[1], (seed, xy, yaw)
        peg_r = task.fixtures[0].horizontal_radius_m
        assert np.linalg.norm(pos[:2] - xy) > peg_r + nut_r  # MimicGen's resampling: no nut on or in the peg
        peg_xy.append(xy)
    assert np.ptp(np.mod(nut_yaws, 2 * math.pi)) > 5.0  # any yaw
    if px is not None:  # the range is used, not a corner of it
        spread = np.ptp(np.array(peg_xy), axis=0)
        assert spread[0] > 0.8 * (px[1] - px[0]) and spread[1] > 0.8 * (py[1] - py[0])


@pytest.fixture(scope="module")
def robosuite_square():
    """robosuite 1.5.1's own NutAssemblySquare: the referee."""
    import robosuite

    env = robosuite.make("NutAssemblySquare", robots="Panda", has_renderer=False, has_offscreen_renderer=False,
                         use_camera_obs=False)
    env.reset()
    yield env
    env.close()


def test_the_rule_agrees_with_robosuites_nut_assembly_square_on_the_same_states(scenes, robosuite_square) -> None:
    """robosuite's ``NutAssemblySquare._check_success`` is the referee: the square nut within 3 cm of peg1 in x
    and y, below 5 cm over the table, the gripper away from it. Both judge the same nut poses, the arm at its
    reset posture (the gripper far above)."""
    env = robosuite_square
    scene = scenes["d0"]
    model, data = scene.model, mujoco.MjData(scene.model)
    scene.reset(data, 10000)
    rng = np.random.default_rng(0)
    peg = np.array([0.23, 0.1])
    verdicts = {True: 0, False: 0}
    for k in range(120):
        xy = peg + rng.uniform(-0.04, 0.04, 2)
        z = 0.82 + rng.uniform(0.0, 0.08)
        yaw = rng.uniform(0, 2 * math.pi)
        qpos = np.array([*xy, z, math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])
        env.sim.data.set_joint_qpos("SquareNut_joint0", qpos)
        env.sim.forward()
        j = model.joint("SquareNut_joint0")
        data.qpos[j.qposadr[0]:j.qposadr[0] + 7] = qpos
        mujoco.mj_forward(model, data)
        want = bool(env._check_success())
        assert task_success(model, data, scene.task) == want, (k, qpos)
        verdicts[want] += 1
    assert min(verdicts.values()) >= 20  # both verdicts were tried


@pytest.mark.slow
@pytest.mark.parametrize("level", SQUARE)
def test_oracle_and_seanet_solve_a_square_episode(tmp_path, level) -> None:
    """The oracle and the checkpoint shipped beside the scene (trained from 10 demonstrations) each solve
    evaluation seed 10000."""
    for perception in ("oracle", "seanet"):
        config = RunConfig(scene=SQUARE[level], perception=perception, episodes=1, seed=10000,
                           out_dir=tmp_path / perception, log=False)
        summary = run_episodes(config, progress=False)
        assert summary["successes"] == 1, (perception, [e["failure"] for e in summary["episodes_list"]])


@pytest.mark.parametrize("level", SQUARE)
def test_the_default_checkpoint_is_shipped_small_from_ten_demonstrations(scenes, level) -> None:
    from hsim.policies.checkpoints import default_checkpoint, load_for_task
    from hsim.policies.registry import PERCEPTION_OF_KIND

    task = scenes[level].task
    path = default_checkpoint(task)
    assert path.is_file(), f"{path} missing: train it with the commands in docs/tasks/square.md"
    assert path.stat().st_size < 25e6
    _model, meta = load_for_task(path, task, "sea_net", PERCEPTION_OF_KIND)
    seeds = meta["train_seeds"] + meta["val_seeds"]
    assert len(seeds) <= 10 and max(seeds) < 10000  # at most 10 demonstrations, never an evaluation seed
