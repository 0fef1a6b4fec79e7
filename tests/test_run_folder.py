"""A run folder belongs to one run at a time: the lock, refusing another run's episodes, --resume, --overwrite;
seeds streamed lazily and workers clamped.

Episodes here run a copy of the nut assembly scene whose task stops at 0.3 s of
simulated time (a timeout after a fraction of a second of wall time), so the
folder logic is exercised without spending minutes on full episodes.
"""

from __future__ import annotations

import itertools
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from hsim.cli import main
from hsim.log.reader import read_episode
from hsim.loop import RunConfig, run_episodes
from hsim.loop.folder import LOCK_FILE
from hsim.loop.runner import seed_stream

from .conftest import NUT_SCENE, REPO


def _run_argv(scene: Path, out: Path | None, *extra: str, episodes: int = 3) -> list[str]:
    argv = ["run", str(scene), "--perception", "oracle", "--episodes", str(episodes), "--seed", "0",
            "--log-inline"]
    return argv + ([] if out is None else ["--out", str(out)]) + list(extra)


def _outcomes(summary: dict) -> dict[int, tuple]:
    return {e["seed"]: (e["success"], e["failure_kind"], e["sim_s"]) for e in summary["episodes_list"]}


def _env() -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", "")}


def test_a_second_run_into_a_busy_folder_is_refused_and_the_first_is_untouched(short_scene, tmp_path) -> None:
    """Two runs into one folder: the second exits 2 naming the first's pid; the first's files stay whole.
    The first asks for 10^9 episodes: its seeds are streamed, so it starts at once."""
    out = tmp_path / "busy"
    first = subprocess.Popen([sys.executable, "-m", "hsim", *_run_argv(short_scene, out, "--json",
                                                                        episodes=1_000_000_000)],
                             cwd=REPO, env=_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.time() + 120
        while time.time() < deadline and first.poll() is None:
            if (out / "summary.json").exists() and json.loads((out / "summary.json").read_text())["episodes"] >= 2:
                break
            time.sleep(0.1)
        assert first.poll() is None, first.communicate()[1][-2000:]
        assert time.time() < deadline, "10^9 episodes did not start promptly"
        second = subprocess.run([sys.executable, "-m", "hsim", *_run_argv(short_scene, out)], cwd=REPO, env=_env(),
                                capture_output=True, text=True, timeout=120, check=False)
        assert second.returncode == 2 and "Traceback" not in second.stderr
        assert second.stderr.count("\n") == 1 and f"another run (pid {first.pid}) is writing to" in second.stderr
    finally:
        first.send_signal(signal.SIGINT)
        _stdout, stderr = first.communicate(timeout=120)
    assert "Traceback" not in stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["interrupted"] is True and summary["episodes"] >= 2
    for e in summary["episodes_list"]:  # every listed episode is whole and the first run's own
        log = read_episode(Path(e["mcap"]))
        assert log.outcome is not None and log.outcome.interrupted is False and log.outcome.seed == e["seed"]


def test_resume_runs_only_the_missing_seeds_with_the_same_outcomes(short_scene, tmp_path, capsys) -> None:
    out = tmp_path / "resumed"
    full = run_episodes(RunConfig(scene=short_scene, perception="oracle", episodes=3, seed=0, out_dir=out,
                                  log_process=False), progress=False, on_note=None)
    # as if killed in the third episode, with seed 1's file lost: only seed 0 is finished
    summary = json.loads((out / "summary.json").read_text())
    summary["episodes_list"] = summary["episodes_list"][:2]
    (out / "summary.json").write_text(json.dumps(summary))
    (out / "episode_1.mcap").unlink()
    kept = summary["episodes_list"][0]
    capsys.readouterr()
    assert main(_run_argv(short_scene, out, "--resume")) == 0
    captured = capsys.readouterr()
    ran = [int(line.split()[1]) for line in captured.out.splitlines() if line.startswith("seed ")]
    assert ran == [1, 2] and "1 of 3 episodes already finished" in captured.err
    resumed = json.loads((out / "summary.json").read_text())
    assert resumed["episodes"] == 3 and resumed["interrupted"] is False
    assert resumed["episodes_list"][0] == kept  # kept as recorded, not run again
    assert _outcomes(resumed) == _outcomes(full)
    assert all(read_episode(out / f"episode_{s}.mcap").outcome.seed == s for s in range(3))


@pytest.mark.parametrize("change", [("--perception", "seanet"), ("--episodes", "4"), ("--seed", "1"),
                                    ("--randomize",), ("--calibration", "x.yaml")])
def test_resume_refuses_another_configuration(short_scene, tmp_path, capsys, change) -> None:
    out = tmp_path / "recorded"
    out.mkdir()
    cfg = RunConfig(scene=short_scene, perception="oracle", episodes=3, seed=0, out_dir=out)
    from hsim.loop.runner import summarize

    (out / "summary.json").write_text(json.dumps(summarize(cfg, [])))
    argv = _run_argv(short_scene, out, "--resume")
    flag = argv.index(change[0]) if change[0] in argv else None
    if flag is None:
        argv += list(change)
    else:
        argv[flag + 1] = change[1]
    capsys.readouterr()
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "cannot resume" in err


def test_another_runs_folder_is_refused_unless_overwrite_and_the_default_folder_is_overwritten(
        short_scene, tmp_path, capsys, monkeypatch) -> None:
    out = tmp_path / "taken"
    assert main(_run_argv(short_scene, out, episodes=1)) == 0
    (out / "episode_99.mcap").write_bytes(b"a stale file of an older run")
    capsys.readouterr()
    assert main(_run_argv(short_scene, out, episodes=1)) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "already holds another run's episodes" in err and "--overwrite" in err
    assert main(_run_argv(short_scene, out, "--overwrite", episodes=1)) == 0
    assert sorted(p.name for p in out.glob("episode_*.mcap")) == ["episode_0.mcap"]  # the older run is gone
    # without --out, runs/latest takes every run, as it always did
    monkeypatch.chdir(tmp_path)
    assert main(_run_argv(short_scene, None, episodes=1)) == 0
    assert main(_run_argv(short_scene, None, episodes=1)) == 0
    assert json.loads((tmp_path / "runs" / "latest" / "summary.json").read_text())["episodes"] == 1
    assert (tmp_path / "runs" / "latest" / LOCK_FILE).exists()


def test_resume_and_overwrite_exclude_each_other(short_scene, capsys) -> None:
    assert main(_run_argv(short_scene, Path("x"), "--resume", "--overwrite")) == 2
    assert "exclude each other" in capsys.readouterr().err


def test_seeds_are_streamed_not_listed() -> None:
    config = RunConfig(scene=NUT_SCENE, episodes=10**18, seed=5)
    seeds = seed_stream(config, skip={6})
    assert not isinstance(seeds, (list, tuple)) and list(itertools.islice(seeds, 3)) == [5, 7, 8]


def test_workers_are_clamped_to_episodes_and_cpus(short_scene, tmp_path, capsys) -> None:
    from hsim.loop.config import available_cpus

    n, note = RunConfig(scene=NUT_SCENE, workers=64, episodes=2).worker_count()
    assert n == min(2, available_cpus()) and "--workers 64 clamped to" in note
    assert RunConfig(scene=NUT_SCENE, workers=1, episodes=2).worker_count() == (1, None)
    capsys.readouterr()
    argv = _run_argv(short_scene, tmp_path / "clamped", "--no-log", "--workers", "64", episodes=1)
    argv.remove("--log-inline")
    assert main(argv) == 0
    err = [ln for ln in capsys.readouterr().err.splitlines() if "clamped" in ln]
    assert err == [("hsim: note: --workers 64 clamped to 1 (at most one worker per episode and per CPU: 1 episodes, "
                    f"{available_cpus()} CPUs)")]


def test_no_log_run_into_an_unwritable_folder_fails_before_the_episode(short_scene, tmp_path, capsys) -> None:
    if os.geteuid() == 0:
        pytest.skip("root writes into read-only folders")
    ro = tmp_path / "read_only"
    ro.mkdir()
    ro.chmod(0o555)
    assert main(_run_argv(short_scene, ro, "--no-log", episodes=1)) == 2
    assert "not writable" in capsys.readouterr().err
