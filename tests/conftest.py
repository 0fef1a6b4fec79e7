from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")
if os.environ.get("PYTEST_XDIST_WORKER"):
    # One of several test processes sharing the cores (pytest-xdist): one torch / OpenMP thread each, and so for
    # the runs it starts. More threads would only spin against the other workers.
    os.environ.setdefault("OMP_NUM_THREADS", "1")

REPO = Path(__file__).resolve().parents[1]
NUT_SCENE = REPO / "scenes" / "nut_assembly.xml"
# torch's kernels as the golden outcomes were recorded (benchmarks/golden_outcomes.py): set before any test
# imports torch, and inherited by every run the suite starts.
os.environ.setdefault("ATEN_CPU_CAPABILITY", json.loads(
    (REPO / "tests" / "data" / "golden_outcomes.json").read_text())["settings"]["cpu_capability"])


def pytest_xdist_auto_num_workers(config) -> int:
    """``pytest -n auto`` (docs/testing.md): one test process per core. (One more measured ~15 %
    faster on two cores, as many tests wait on the runs they start, but loads the signal tests' runs harder.)"""
    return os.cpu_count() or 1


def scene_with_task_edit(folder: Path, scene: Path, edit) -> Path:
    """A copy of ``scene`` in ``folder`` beside its task file as ``edit`` changed it (a dict, edited in place)."""
    task_name = scene.name.removesuffix(".xml") + ".task.json"
    task = json.loads(scene.with_name(task_name).read_text())
    edit(task)
    shutil.copy(scene, folder / scene.name)
    (folder / task_name).write_text(json.dumps(task))
    return folder / scene.name


@pytest.fixture(scope="session")
def nut_scene():
    from hsim.scene import load

    return load(NUT_SCENE)


def timed_scene(folder: Path, time_limit_s: float) -> Path:
    """A copy of the nut assembly scene in ``folder`` with the time limit ``time_limit_s``."""
    return scene_with_task_edit(folder, NUT_SCENE, lambda task: task.update(time_limit_s=time_limit_s))


@pytest.fixture(scope="module")
def short_scene(tmp_path_factory) -> Path:
    """The nut assembly scene with a 0.3 s time limit: each episode a timeout after a fraction of a second."""
    return timed_scene(tmp_path_factory.mktemp("short_scene"), 0.3)


MEDIUM_LIMIT_S = 8.0  # an episode of ~1-1.5 s wall: long enough to be stopped inside, a third of a full one
TIMED_OUT = {"success": False, "failure_kind": "timeout", "sim_s": 8.01}  # each medium episode's outcome


@pytest.fixture(scope="session")
def medium_scene(tmp_path_factory) -> Path:
    """The nut assembly scene with an 8 s time limit, for tests of a run's processes and stops: every episode
    ends as :data:`TIMED_OUT`, before the task is done."""
    return timed_scene(tmp_path_factory.mktemp("medium_scene"), MEDIUM_LIMIT_S)


@pytest.fixture(scope="session")
def plain_demo_dir(tmp_path_factory) -> Path:
    """One real demonstration of the nut assembly as it is (no randomisation): seed 3, 4 camera frames with
    labels per simulated second, every topic logged. Shared by the tests that read a demonstration's log
    (read only: a test that writes makes its own folder)."""
    from hsim.demos.collect import CollectConfig, collect_demos

    out = tmp_path_factory.mktemp("plain_demo")
    summary = collect_demos(CollectConfig(NUT_SCENE, episodes=1, seed=3, out_dir=out, frame_rate_hz=4.0,
                                          randomize=False), progress=False)
    assert summary["successes"] == 1
    return out
