"""SEA Net in the closed loop, with the checkpoint shipped beside the scene."""

from __future__ import annotations

import pytest

from hsim.loop import RunConfig, run_episodes
from hsim.policies.checkpoints import default_checkpoint, load_for_task
from hsim.policies.registry import PERCEPTION_OF_KIND
from hsim.scene import load

from .conftest import NUT_SCENE, REPO


SCENES = [NUT_SCENE, REPO / "scenes" / "nut_assembly_d1.xml", REPO / "scenes" / "nut_assembly_d2.xml",
          REPO / "scenes" / "pick_place_can.xml", REPO / "scenes" / "stack.xml"]

#: Per shipped checkpoint: seeds (S, S+1) whose outcome is known, each solved (success rates belong to
#: benchmarks: `python -m hsim run scenes/TASK.xml --episodes 100 --seed 10000`).
SOLVED_SEEDS = {"nut_assembly": 10000, "nut_assembly_d1": 10000, "nut_assembly_d2": 10000,
                "pick_place_can": 10000, "stack": 10000}


@pytest.mark.parametrize("scene", SCENES, ids=lambda p: p.stem)
def test_default_checkpoint_is_shipped_small_and_for_this_task(scene) -> None:
    task = load(scene).task
    path = default_checkpoint(task)
    assert path.is_file(), f"{path} missing: train it with the command in the README"
    assert path.stat().st_size < 25e6
    _model, meta = load_for_task(path, task, "sea_net", PERCEPTION_OF_KIND)
    assert max(meta["train_seeds"] + meta["val_seeds"]) < 10000  # never an evaluation seed
    assert meta["val_metrics"]["classification"] >= 0.9


@pytest.mark.slow
@pytest.mark.parametrize("scene", SCENES, ids=lambda p: p.stem)
def test_seanet_solves_seeded_evaluation_episodes(tmp_path, scene) -> None:
    """The shipped checkpoint solves each of its fixed seeds, every sub-task decided, no wrong object held."""
    config = RunConfig(scene=scene, perception="seanet", episodes=2, seed=SOLVED_SEEDS[scene.stem], out_dir=tmp_path,
                       log=False)
    summary = run_episodes(config, progress=False)
    assert summary["successes"] == 2, [e["failure"] for e in summary["episodes_list"]]
    steps = len(load(scene).task.subtasks)  # a decision per sub-task, and the one that sees it done
    assert all(e["stats"]["decisions"] >= steps + 1 for e in summary["episodes_list"])
    assert all(e["stats"]["wrong_object"] == 0 for e in summary["episodes_list"])


def test_latency_benchmark_refuses_a_missing_checkpoint_in_one_line(tmp_path) -> None:
    import subprocess
    import sys
    from pathlib import Path

    script = Path(__file__).resolve().parents[1] / "benchmarks" / "seanet_latency.py"
    proc = subprocess.run([sys.executable, str(script), "--compare", str(tmp_path / "nope.seanet.pt")],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert lines and "nope.seanet.pt does not exist" in lines[-1] and "Traceback" not in proc.stderr
