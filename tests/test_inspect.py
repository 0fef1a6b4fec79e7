"""``hsim inspect``: episode summaries, run tables, truncated files, video and frames."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from hsim.cli import main
from hsim.errors import TruncatedMcap
from hsim.tools.inspect_log import count_video_frames, format_inspection, inspect_path, write_frames, write_video
from tests.test_mcap_log import rendered, write_synthetic_episode  # noqa: F401  (fixture)


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory, rendered) -> Path:  # noqa: F811
    """A run folder: seeds 0 and 1 (success, failure), seed 2 truncated, and summary.json."""
    d = tmp_path_factory.mktemp("run")
    write_synthetic_episode(d, 0, rendered, sim_s=1.5)
    write_synthetic_episode(d, 1, rendered, sim_s=1.5, success=False)
    full = write_synthetic_episode(d, 2, rendered, sim_s=1.5)
    data = full.path.read_bytes()
    full.path.write_bytes(data[: len(data) // 2])
    summary = {
        "scene": "scenes/nut_assembly.xml", "perception": "oracle", "episodes": 3, "successes": 1,
        "success_rate": 1 / 3,
        "episodes_list": [
            {"seed": 0, "success": True, "wall_s": 1.0, "sim_s": 1.5, "mcap": "episode_0.mcap", "failure": None},
            {"seed": 1, "success": False, "wall_s": 1.0, "sim_s": 1.5, "mcap": "episode_1.mcap", "failure": "nut not on peg"},
            {"seed": 2, "success": False, "wall_s": 1.0, "sim_s": 0.7, "mcap": "episode_2.mcap", "failure": "interrupted"},
        ],
    }
    (d / "summary.json").write_text(json.dumps(summary))
    return d


def test_inspect_episode_file(run_dir):
    info = inspect_path(run_dir / "episode_0.mcap")
    assert info["kind"] == "episode" and not info["truncated"]
    assert info["duration_s"] == pytest.approx(1.5)
    topics = {t["topic"]: t for t in info["topics"]}
    assert topics["/joint_states"]["count"] == 76 and topics["/joint_states"]["rate_hz"] == pytest.approx(50.0)
    assert topics["/hsim/episode"]["count"] == 1
    assert info["outcome"]["success"] is True
    timeline = info["decisions"]
    assert [d["sub_task"] for d in timeline] == ["pick_square", "place_square"]
    assert timeline[0]["result"] == {"t_s": pytest.approx(0.5), "kind": "primitive_end", "primitive": "pick",
                                     "success": True, "reason": None}
    assert len(timeline[0]["pixels_uv"]) == 2 and len(timeline[0]["target_world_m"]) == 2
    assert info["bytes_per_sim_s"] > 0
    text = format_inspection(info)
    assert "SUCCESS" in text and "pick_square" in text and "/tf" in text and "50.00 Hz" in text


def test_inspect_truncated_file_raises_one_line(run_dir):
    with pytest.raises(TruncatedMcap, match=r"truncated .*recovered \d+ messages"):
        inspect_path(run_dir / "episode_2.mcap")


def test_inspect_run_folder(run_dir):
    info = inspect_path(run_dir)
    assert info["kind"] == "run" and info["episodes"] == 3
    assert [r["seed"] for r in info["rows"]] == [0, 1, 2]
    assert [r["status"] for r in info["rows"]] == ["complete", "complete", "truncated"]
    assert info["successes"] == 1 and info["judged"] == 2 and info["success_rate"] == pytest.approx(0.5)
    assert info["truncated"] == [2] and info["summary_disagrees_for_seeds"] == []
    assert info["summary"]["success_rate"] == pytest.approx(1 / 3)
    text = format_inspection(info)
    assert "1/2 successful" in text and "truncated" in text and "nut not on peg" in text


def test_cli_good_file_text_and_json(run_dir, capsys):
    assert main(["inspect", str(run_dir / "episode_0.mcap")]) == 0
    out = capsys.readouterr().out
    assert "outcome: SUCCESS" in out and "decisions (2)" in out
    assert main(["inspect", str(run_dir / "episode_0.mcap"), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["outcome"]["seed"] == 0


def test_cli_truncated_file_is_one_line_and_nonzero(run_dir, capsys):
    rc = main(["inspect", str(run_dir / "episode_2.mcap")])
    captured = capsys.readouterr()
    assert rc != 0 and captured.out == ""
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and "truncated" in lines[0] and "recovered" in lines[0]
    assert "Traceback" not in captured.err


def test_cli_missing_path(tmp_path, capsys):
    assert main(["inspect", str(tmp_path / "nope.mcap")]) != 0
    err = capsys.readouterr().err
    assert "no such file" in err and len(err.strip().splitlines()) == 1


def test_cli_run_folder(run_dir, capsys):
    assert main(["inspect", str(run_dir)]) == 0
    out = capsys.readouterr().out
    assert "3 episodes" in out and "50.0%" in out


def test_cli_video_and_frames(run_dir, tmp_path, capsys):
    mp4, frames = tmp_path / "ep0.mp4", tmp_path / "frames"
    assert main(["inspect", str(run_dir / "episode_0.mcap"), "--video", str(mp4), "--frames", str(frames)]) == 0
    # 1.5 s at 4 Hz = 7 camera frames; the two decision overlays replace the frames at t = 0 and 1 s.
    assert count_video_frames(mp4) == 7
    pngs = sorted(frames.glob("*.png"))
    assert len(pngs) == 7 and sum(p.name.startswith("overlay_") for p in pngs) == 2
    assert "video:" in capsys.readouterr().out


def test_write_video_reports_read_back(run_dir, tmp_path):
    v = write_video(run_dir / "episode_1.mcap", tmp_path / "v.mp4")
    assert v["frames"] == v["frames_read_back"] == 7 and v["fps"] == pytest.approx(4.0)
    f = write_frames(run_dir / "episode_1.mcap", tmp_path / "f")
    assert f["frames"] == 7


@pytest.mark.parametrize("ee_offset_m, nut_dz_m, expected", [(0.2, 0.0, True), (0.02, 0.0, False), (0.2, 0.1, False)])
def test_success_recomputed_from_tf(tmp_path, ee_offset_m, nut_dz_m, expected):
    """robosuite's rule on the last /tf poses: nuts on their pegs, low, gripper clear."""
    import numpy as np

    from hsim.tools.inspect_log import success_from_log
    from hsim.failures import Outcome
    from hsim.log.reader import read_episode
    from hsim.log.writer import EpisodeLogger
    from hsim.world.task import load_task, task_path_for

    scene = Path(__file__).resolve().parents[1] / "scenes" / "nut_assembly.xml"
    task = load_task(task_path_for(scene))
    unit = np.array([1.0, 0.0, 0.0, 0.0])
    pegs = {"peg1": np.array([0.23, 0.1, 0.85]), "peg2": np.array([0.23, -0.1, 0.85])}
    z = task.table_top_z_m + 0.01 + nut_dz_m
    with EpisodeLogger(tmp_path, 0, scene=str(scene)) as log:
        log.log_transforms(0.0, {k: (v, unit) for k, v in pegs.items()})  # static, once
        log.log_transforms(0.0, {"SquareNut_main": (np.zeros(3), unit), "RoundNut_main": (np.ones(3), unit),
                                 "ee": (np.zeros(3), unit)})
        final = {"SquareNut_main": (pegs["peg1"] * [1, 1, 0] + [0.01, 0, z], unit),
                 "RoundNut_main": (pegs["peg2"] * [1, 1, 0] + [0, 0.01, z], unit)}
        final["ee"] = (final["SquareNut_main"][0] + [0, 0, ee_offset_m], unit)
        log.log_transforms(5.0, final)
        log.close(Outcome(expected))
    rec = success_from_log(read_episode(log.path), task)
    assert rec is not None and rec["success"] is expected
    info = inspect_path(tmp_path)
    assert info["rows"][0]["success_from_tf"] is expected and info["tf_disagrees_for_seeds"] == []
