"""A full disk, injected with ``HSIM_TEST_ENOSPC_AFTER_BYTES`` (:mod:`hsim.log.logfile`): one error, one line,
exit 2, summary.json listing the finished episodes; never a flood of McapError lines or a traceback."""

from __future__ import annotations

import errno
import json
import logging
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import hsim.log.logfile as logfile
from hsim.errors import DiskFull
from hsim.failures import FailureKind
from hsim.log.logfile import ENOSPC_AFTER_ENV, LogFile
from hsim.log.reader import read_episode
from hsim.log.writer import EpisodeLogger
from hsim.loop.config import RunConfig

from .conftest import NUT_SCENE, REPO


@pytest.fixture
def disk(monkeypatch):
    """``disk(n)``: this process's log files fail with ENOSPC once n bytes in all were written through them."""
    def fill_after(n: int) -> None:
        monkeypatch.setenv(ENOSPC_AFTER_ENV, str(n))
        monkeypatch.setattr(logfile, "_written_total", 0)
    return fill_after


def test_log_file_fills_up_after_n_bytes(tmp_path, disk) -> None:
    disk(100)
    f = LogFile(tmp_path / "a.bin")
    assert f.write(b"x" * 60) == 60 and f.error is None
    with pytest.raises(OSError) as info:
        f.write(b"y" * 60)
    assert info.value.errno == errno.ENOSPC and f.error is info.value
    f.close()
    assert (tmp_path / "a.bin").read_bytes() == b"x" * 60 + b"y" * 40  # what still fitted
    g = LogFile(tmp_path / "b.bin")  # the disk stays full for every file
    with pytest.raises(OSError):
        g.write(b"z")
    g.close()
    assert logfile._failed_open == 0  # closed failed files no longer silence foxglove-sdk


def _poses() -> dict:
    return {"SquareNut_main": (np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0]))}


def test_episode_logger_raises_one_disk_full_and_writes_nothing_more(tmp_path, disk, caplog, capfd) -> None:
    disk(30_000)
    rng = np.random.default_rng(0)
    caplog.set_level(logging.DEBUG)
    calls = 0
    log = EpisodeLogger(tmp_path, 3, scene="s.xml", perception="oracle")
    with pytest.raises(DiskFull, match=r"^disk full: cannot write episode log .*episode_3\.mcap \(No space left"):
        with log:
            for i in range(400):  # 20 s of sim time: a flush each second
                log.log_transforms(i * 0.05, _poses())
                log.log_image(i * 0.05, "cam", rng.integers(0, 256, (64, 64, 3), dtype=np.uint8))  # ~12 kB each
                calls += 1
    assert calls < 40  # stopped at the first flush that met the full disk, not at the end
    assert log.closed and logfile._failed_open == 0
    assert log.close() is None  # closing again is a no-op
    out, err = capfd.readouterr()
    assert "McapError" not in err and "Mcap" not in out and len(err.strip().splitlines()) <= 1, err[-2000:]
    assert not [r for r in caplog.records if r.name.startswith("foxglove") and r.levelno >= logging.WARNING], \
        caplog.records[:3]
    partial = read_episode(tmp_path / "episode_3.mcap", allow_truncated=True)  # what reached the disk reads back
    assert partial.truncated and partial.outcome is None
    # the next file on a disk with room again is written as always
    disk(10 ** 12)
    with EpisodeLogger(tmp_path, 4) as ok:
        ok.log_transforms(0.0, _poses())
    assert read_episode(tmp_path / "episode_4.mcap").outcome is not None


def test_summary_that_cannot_be_written_either_is_said(tmp_path, monkeypatch) -> None:
    from hsim.loop.stopped import stopped_by_disk_full

    config = RunConfig(NUT_SCENE, perception="oracle", episodes=3, seed=0, out_dir=tmp_path)
    err = stopped_by_disk_full(config, DiskFull("disk full: cannot write episode log x.mcap (No space left)"))
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["interrupted"] is True and summary["episodes_list"] == [] and "x.mcap" in summary["error"]
    assert "0 finished episodes are listed in" in str(err) and "--resume" in str(err)

    def full(self, *a, **kw):
        raise OSError(errno.ENOSPC, "No space left on device", str(self))

    monkeypatch.setattr(Path, "write_text", full)
    err = stopped_by_disk_full(config, OSError(errno.ENOSPC, "No space left on device", str(tmp_path / "s.json")))
    assert isinstance(err, DiskFull) and "could not be written either" in str(err) and "--resume" in str(err)
    assert "\n" not in str(err) and not (tmp_path / "summary.json.tmp").exists()


def _run(out: Path, after_bytes: int, *flags: str, scene: Path = NUT_SCENE) -> subprocess.CompletedProcess:
    env = {**os.environ, ENOSPC_AFTER_ENV: str(after_bytes), "OMP_NUM_THREADS": "1"}
    return subprocess.run([sys.executable, "-m", "hsim", "run", str(scene), "--perception", "oracle",
                           "--episodes", "2", "--seed", "0", "--out", str(out), "--json", *flags],
                          cwd=REPO, env=env, capture_output=True, text=True, timeout=900)


def _one_error_line(proc: subprocess.CompletedProcess) -> str:
    assert proc.returncode == 2, proc.stderr[-3000:]
    assert "Traceback" not in proc.stderr and "McapError" not in proc.stderr, proc.stderr[-3000:]
    lines = [ln for ln in proc.stderr.strip().splitlines() if not ln.startswith("hsim: note:")]
    assert len(lines) == 1, proc.stderr[-3000:]
    assert lines[0].startswith("hsim run: error: disk full: cannot write episode log") and "--resume" in lines[0]
    return lines[0]


@pytest.mark.slow
@pytest.mark.parametrize("flags", [("--workers", "1"), ("--workers", "1", "--log-inline"), ("--workers", "2")],
                         ids=["writer-process", "inline", "workers"])
def test_run_on_a_full_disk_ends_in_one_line_with_a_summary(tmp_path, flags) -> None:
    out = tmp_path / "run"
    line = _one_error_line(_run(out, 30_000, *flags))
    summary = json.loads((out / "summary.json").read_text())
    assert summary["interrupted"] is True and summary["episodes_list"] == [] and "disk full" in summary["error"]
    assert "0 finished episodes" in line


@pytest.mark.slow
def test_episodes_finished_before_the_disk_filled_are_listed_and_resumable(tmp_path, medium_scene) -> None:
    out = tmp_path / "run"
    # episode 0 fits (~0.63 MB of 8 simulated seconds), episode 1 does not
    line = _one_error_line(_run(out, 850_000, "--log-inline", scene=medium_scene))
    summary = json.loads((out / "summary.json").read_text())
    assert [e["seed"] for e in summary["episodes_list"]] == [0] and summary["interrupted"] is True
    assert "1 finished episodes are listed" in line and "episode_1.mcap" in line
    first = read_episode(out / "episode_0.mcap").outcome
    assert first.interrupted is False and first.failure_kind is FailureKind.TIMEOUT
    # with room again, --resume runs only the missing seed
    proc = subprocess.run([sys.executable, "-m", "hsim", "run", str(medium_scene), "--perception", "oracle",
                           "--episodes", "2", "--seed", "0", "--out", str(out), "--json", "--resume"],
                          cwd=REPO, capture_output=True, text=True, timeout=900,
                          env={k: v for k, v in os.environ.items() if k != ENOSPC_AFTER_ENV})
    assert proc.returncode == 0, proc.stderr[-3000:]
    summary = json.loads((out / "summary.json").read_text())
    assert [e["seed"] for e in summary["episodes_list"]] == [0, 1] and summary["interrupted"] is False
