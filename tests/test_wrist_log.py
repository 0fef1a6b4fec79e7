"""``/hsim/wrist``: the wrist force-torque sensor in a real episode's log, as the robot measures it."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hsim.log.messages import TOPIC_WRIST
from hsim.log.reader import read_episode


@pytest.fixture(scope="module")
def log(plain_demo_dir):
    (path,) = sorted(plain_demo_dir.glob("episode_*.mcap"))
    return read_episode(path, decode_images=False)


def test_every_state_sample_has_its_wrist_reading(log) -> None:
    assert len(log.wrist) == len(log.joint_states) > 100
    assert [r.t_s for r in log.wrist] == [r.t_s for r in log.joint_states]
    for r in log.wrist:
        m = r.message
        assert m.site == "gripper0_right_ft_frame"
        values = [*m.force_N, *m.torque_Nm, *m.external_force_world_N, *m.external_torque_site_Nm]
        assert len(values) == 12 and all(math.isfinite(v) for v in values)


def test_at_rest_the_sensor_reads_the_hands_weight_and_no_contact(log, nut_scene) -> None:
    """The first sample (the arm still at its start): the raw force is the hand's weight, the contact force
    about nothing."""
    from controllers import bind
    from controllers.sensors import wrist_sensor_id
    import mujoco

    model = nut_scene.model
    robot = bind(nut_scene.task.robot, model)
    sensor = wrist_sensor_id(model, robot, mujoco.mjtSensor.mjSENS_FORCE)
    hand = int(model.site_bodyid[model.sensor_objid[sensor]])
    weight_N = float(model.body_subtreemass[hand]) * float(np.linalg.norm(model.opt.gravity))
    first = log.wrist[0].message
    assert abs(np.linalg.norm(first.force_N) - weight_N) < 0.1 * weight_N
    assert np.linalg.norm(first.external_force_world_N) < 1.0


def test_the_fingers_on_a_nut_show_as_contact_force(log) -> None:
    """Somewhere in the episode (its grasps, the nut on its peg) the contact force rises well above the
    sensor's resting noise, and most of the time it stays near zero (the arm moves freely)."""
    norms = np.array([np.linalg.norm(r.message.external_force_world_N) for r in log.wrist])
    assert norms.max() > 5.0 and np.median(norms) < 1.0


def test_inspect_reports_the_peak_and_the_layout_plots_it(log) -> None:
    from hsim.tools.foxglove_layout import episode_layout, layout_for_log, layout_topics
    from hsim.tools.inspect_log import inspect_episode, inspect_path

    info = inspect_episode(log.path)
    norms = [float(np.linalg.norm(r.message.external_force_world_N)) for r in log.wrist]
    assert info["wrist"]["max_external_force_N"] == pytest.approx(max(norms))
    assert info["wrist"]["samples"] == len(norms)
    run = inspect_path(log.path.parent)  # a run folder: each episode's peak and the run's
    assert run["max_contact_force_N"] == pytest.approx(max(norms)) == run["rows"][0]["max_contact_force_N"]
    assert TOPIC_WRIST in layout_topics(layout_for_log(log.path))
    assert TOPIC_WRIST not in layout_topics(episode_layout("hsim_perception", ["j1"], wrist=False))
