"""The writer process: same file as in-process logging, exact stream frames, nothing lost."""

from __future__ import annotations

import subprocess
import sys

import mujoco
import numpy as np
import pytest

import hsim  # noqa: F401  (sets MUJOCO_GL before mujoco is imported)
from hsim.errors import InvalidConfig
from hsim.failures import FailureKind, Outcome
from hsim.log.messages import EventKind, EventMessage
from hsim.log.process import LogWriterError, LogWriterProcess, apply_kinematic_state, kinematic_state
from hsim.log.reader import read_episode
from hsim.log.writer import EpisodeLogger
from hsim.loop import RunConfig
from hsim.world.render import CameraRenderer

SCENE = "scenes/nut_assembly.xml"


def _arm_states(scene, n: int) -> list[mujoco.MjData]:
    """n states with the arm at random poses over the table (it crosses the view)."""
    rng = np.random.default_rng(0)
    states = []
    for seed in range(n):
        d = mujoco.MjData(scene.model)
        scene.reset(d, seed)
        for j in scene.task.robot.arm_joints[:6]:
            d.qpos[scene.joint_qpos_adr(j)] += rng.uniform(-0.6, 0.6)
        mujoco.mj_forward(scene.model, d)
        states.append(d)
    return states


def test_kinematic_state_round_trip_renders_the_same_frame(nut_scene):
    cam = nut_scene.task.camera
    src = _arm_states(nut_scene, 1)[0]
    dst = mujoco.MjData(nut_scene.model)  # at the model's default pose: a different image
    with CameraRenderer(nut_scene.model, cam.name, cam.width, cam.height) as r:
        before = r.rgb(dst)
        apply_kinematic_state(dst, kinematic_state(src))
        assert np.array_equal(r.rgb(dst), r.rgb(src))
        assert not np.array_equal(before, r.rgb(src))


def test_stream_frames_from_the_writer_equal_in_process_renders(nut_scene, tmp_path):
    """The child renders the exact pixels the physics process would have (perception quality)."""
    cam = nut_scene.task.camera
    states = _arm_states(nut_scene, 4)
    with LogWriterProcess(SCENE, cam.name, cam.width, cam.height, antialias=True) as writer:
        with writer.open(tmp_path / "proc", 1) as log:
            for i, d in enumerate(states):
                log.log_camera_frame(0.5 * i, cam.name, d)
                log.log_event(0.5 * i, EventMessage(kind=EventKind.EXPERT_PHASE, phase=i))
    with CameraRenderer(nut_scene.model, cam.name, cam.width, cam.height) as r, \
            EpisodeLogger(tmp_path / "inline", 1) as inline:
        expected = [r.rgb(d) for d in states]
        for i, d in enumerate(states):
            inline.log_camera_frame(0.5 * i, cam.name, d, r)
            inline.log_event(0.5 * i, EventMessage(kind=EventKind.EXPERT_PHASE, phase=i))
    proc, ref = read_episode(tmp_path / "proc" / "episode_1.mcap"), read_episode(tmp_path / "inline" / "episode_1.mcap")
    assert [im.t_s for im in proc.images] == [0.0, 0.5, 1.0, 1.5]
    for got, want, inl in zip(proc.images, expected, ref.images):
        assert np.array_equal(got.rgb, want)
        assert got.data == inl.data  # the same PNG bytes
    assert {k: v.count for k, v in proc.topics.items()} == {k: v.count for k, v in ref.topics.items()}
    assert proc.outcome.interrupted is False and not proc.truncated
    assert [e.message for e in proc.events] == [e.message for e in ref.events]


def test_preview_stream_is_close_to_perception_frames(nut_scene, tmp_path):
    cam = nut_scene.task.camera
    d = _arm_states(nut_scene, 1)[0]
    samples = nut_scene.model.vis.quality.offsamples
    with CameraRenderer(nut_scene.model, cam.name, cam.width, cam.height) as exact, \
            CameraRenderer(nut_scene.model, cam.name, cam.width, cam.height, antialias=False) as preview:
        a, b = exact.rgb(d).astype(int), preview.rgb(d).astype(int)
    assert nut_scene.model.vis.quality.offsamples == samples  # restored after making the context
    assert not np.array_equal(a, b)  # edges are not multisampled
    assert np.abs(a - b).mean() < 3.0


def test_culling_out_of_view_geoms_changes_no_pixel(nut_scene):
    cam = nut_scene.task.camera
    with CameraRenderer(nut_scene.model, cam.name, cam.width, cam.height, cull=False) as full, \
            CameraRenderer(nut_scene.model, cam.name, cam.width, cam.height, cull=True) as culled:
        for d in _arm_states(nut_scene, 5):
            assert np.array_equal(full.rgb(d), culled.rgb(d))
            assert np.array_equal(full.depth_m(d), culled.depth_m(d))
            assert np.array_equal(full.segmentation_body(d), culled.segmentation_body(d))
    assert (nut_scene.model.geom_group != 5).all()  # the model is left as it was


def test_writer_errors_surface_at_close(tmp_path):
    with LogWriterProcess(SCENE, "hsim_perception", 128, 128) as writer:
        log = writer.open(tmp_path, 2)
        log.log_joint_states(0.0, ["a", "b"], [1.0])  # 1 position for 2 names
        with pytest.raises(LogWriterError, match="log_joint_states: ValueError: positions has 1 values for 2"):
            log.close(Outcome(False))
        # the writer survives and serves the next episode
        with writer.open(tmp_path, 3) as log3:
            log3.log_event(0.0, EventMessage(kind=EventKind.GRASP))
    assert read_episode(tmp_path / "episode_3.mcap").outcome.success is False


_ORPHAN_SCRIPT = """
import os, sys
import numpy as np
from hsim.log.process import LogWriterProcess
def main():
    writer = LogWriterProcess("scenes/nut_assembly.xml", "hsim_perception", 128, 128)
    log = writer.open(sys.argv[1], 7)
    for i in range(100):
        log.log_transforms(i * 0.02, {"SquareNut_main": (np.array([i, 0.0, 0.0]), np.array([1.0, 0.0, 0.0, 0.0]))})
    log.flush()
    os._exit(3)  # a hard death of the physics process: no close, no atexit
if __name__ == "__main__":
    main()
"""


def test_physics_process_death_leaves_a_complete_file(tmp_path):
    """The writer sees its pipe close, finishes the file as interrupted and exits."""
    script = tmp_path / "orphan.py"
    script.write_text(_ORPHAN_SCRIPT)
    proc = subprocess.run([sys.executable, str(script), str(tmp_path)], timeout=120)
    assert proc.returncode == 3
    path = tmp_path / "episode_7.mcap"
    for _ in range(100):  # the orphaned writer finishes within moments
        try:
            log = read_episode(path)
            break
        except Exception:
            import time
            time.sleep(0.1)
    else:
        pytest.fail("the orphaned writer did not finish the file")
    assert not log.truncated
    assert log.outcome.interrupted is True and log.outcome.failure_kind is FailureKind.INTERRUPTED
    assert log.topics["/tf"].count == 100


def test_log_process_needs_one_worker():
    with pytest.raises(InvalidConfig, match="workers == 1"):
        RunConfig(scene=SCENE, workers=2, log_process=True)
