"""Runs on Ray (``--ray``): the outcomes of a serial run, a worker's death, Ctrl-C, a second node, a study.

Real Ray: a local two-CPU instance shared by the in-process tests of this
module, a local instance per ``python -m hsim ... --ray`` subprocess, and a
head plus a second node (``ray start --block``, stopped by ending those
processes only). The oracle's serial outcomes of seeds 0-99 are
tests/data/golden_outcomes.json; the stop and death tests run the 8 s
``medium_scene`` (every episode a timeout) or the 0.3 s ``short_scene``.
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import pytest

from hsim.failures import FailureKind
from hsim.log.reader import read_episode
from hsim.loop.ray_cluster import WORKER_NICENESS
from hsim.loop.workers import CRASH_ENV

from .conftest import NUT_SCENE, REPO
from .test_workers import (_check_listed, _cmdline, _descendants, _interrupted_files, _listed, _open_episode,
                           _still_alive, _timed_out, _wait_for)

ray = pytest.importorskip("ray", reason="Ray is not installed (pip install -e \".[ray]\")")

OUTCOME = ("success", "failure_kind", "sim_s")


def _env(**extra: str) -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""), **extra}


@pytest.fixture(scope="module")
def ray_instance():
    """One local two-CPU Ray instance for the in-process tests (runs reuse it and leave it up)."""
    os.environ["PYTHONPATH"] = _env()["PYTHONPATH"]  # the workers import this checkout
    ray.init(address="local", num_cpus=2, include_dashboard=False, log_to_driver=False, logging_level="ERROR",
             _system_config={"worker_niceness": WORKER_NICENESS})  # as a run's own instance: on a busy host too
    yield ray
    ray.shutdown()


def _outcomes(summary: dict) -> dict[int, tuple]:
    return {e["seed"]: tuple(e[k] for k in OUTCOME) for e in summary["episodes_list"]}


# -- without processes ------------------------------------------------------------------------


def test_without_ray_the_flag_fails_in_one_line(monkeypatch, capsys, tmp_path) -> None:
    from hsim.cli import main

    monkeypatch.setitem(sys.modules, "ray", None)  # import ray raises ImportError, as without the extra
    rc = main(["run", str(NUT_SCENE), "--perception", "oracle", "--episodes", "1", "--ray", "--out", str(tmp_path)])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and err == ['hsim run: error: --ray needs Ray, which is not installed: pip install -e ".[ray]"']
    assert not (tmp_path / "summary.json").exists()  # refused before any work


def test_the_flags_parse_into_a_ray_config() -> None:
    from hsim.cli import build_parser
    from hsim.cli.args import config_from_args
    from hsim.errors import InvalidConfig
    from hsim.loop.config import RunConfig
    from hsim.cli.args import ray_config_from_args
    from hsim.loop.ray_cluster import LOCAL, RayConfig

    parser = build_parser()
    for verb in ("run", "collect", "robustness"):
        assert ray_config_from_args(parser.parse_args([verb, "s.xml"])) is None
        args = parser.parse_args([verb, "s.xml", "--ray"])
        assert ray_config_from_args(args) == RayConfig(LOCAL, 0.0) and RayConfig().starts_local
    args = parser.parse_args(["run", "s.xml", "--ray", "auto", "--ray-gpus-per-worker", "0.5", "--workers", "8"])
    config = config_from_args(RunConfig, args, ray=ray_config_from_args(args))
    assert config.ray == RayConfig("auto", 0.5) and not config.ray.starts_local and config.workers == 8
    assert ray_config_from_args(parser.parse_args(["study", "sequential", "--ray", "10.0.0.1:6379"])).address \
        == "10.0.0.1:6379"
    with pytest.raises(InvalidConfig, match="needs --ray"):
        ray_config_from_args(parser.parse_args(["run", "s.xml", "--ray-gpus-per-worker", "1"]))
    with pytest.raises(InvalidConfig, match="-1"):
        RayConfig(gpus_per_worker=-1)
    with pytest.raises(InvalidConfig, match="Ray workers log in-process"):
        RunConfig(scene="s.xml", log_process=True, ray=RayConfig())


# -- a shared local instance, in-process ---------------------------------------------------------


def test_a_ray_run_gives_the_serial_outcomes_and_delivers_every_file(ray_instance, tmp_path, short_scene) -> None:
    from hsim.loop import RunConfig, run_episodes
    from hsim.loop.ray_cluster import RayConfig

    lines: list[str] = []
    summary = run_episodes(RunConfig(scene=NUT_SCENE, perception="oracle", episodes=2, seed=0, workers=2,
                                     out_dir=tmp_path / "nut", ray=RayConfig()), progress=False,
                           on_episode=lambda e: lines.append(e["seed"]))
    assert sorted(lines) == [0, 1] and summary["interrupted"] is False
    assert _check_listed(summary) == {0, 1}  # the golden serial outcomes, each file complete in --out
    assert sorted(p.name for p in (tmp_path / "nut").iterdir()) == \
        [".hsim.lock", *[f"episode_{s}.mcap" for s in range(2)], "summary.json"]
    # another failure kind than success, against a serial run made here
    serial = run_episodes(RunConfig(scene=short_scene, perception="oracle", episodes=3, seed=5,
                                    out_dir=tmp_path / "serial"), progress=False)
    on_ray = run_episodes(RunConfig(scene=short_scene, perception="oracle", episodes=3, seed=5, workers=2,
                                    out_dir=tmp_path / "ray", ray=RayConfig()), progress=False)
    assert _outcomes(on_ray) == _outcomes(serial) and {e["failure_kind"] for e in serial["episodes_list"]} == \
        {"timeout"}
    assert on_ray["failures_by_kind"] == serial["failures_by_kind"]


def test_a_study_on_ray_gives_the_cell_figures_of_a_local_one(ray_instance, tmp_path, monkeypatch) -> None:
    from hsim.loop.ray_cluster import RayConfig
    from hsim.loop.ray_tasks import ray_map
    from perception.studies import study
    from perception.data import synthetic

    small = (synthetic.simplified_sequential(10, 0, size=64), synthetic.simplified_sequential(2, 1, size=64))
    monkeypatch.setattr(study, "_datasets", lambda name: small)
    tiny = dataclasses.replace(study.preset("cpu"), input_hw=(32, 32), width=0.125, regression_width=0.125,
                               min_steps=2, max_steps=2, heatmap_steps=3, batch_size=4)
    monkeypatch.setattr(study, "preset", lambda name: tiny)

    def cells(result: dict) -> list[dict]:
        return [{k: v for k, v in c.items() if not k.endswith("wall_s")} for c in result["cells"]]

    local = study.run_study("simplified-sequential", "cpu", tmp_path / "local", models=["sea_net", "yolo"],
                            cache_dir=tmp_path / "cache_local", execution=study.CellExecution(progress=False))
    with ray_map(RayConfig(), num_cpus=2) as cell_map:
        remote = study.run_study("simplified-sequential", "cpu", tmp_path / "ray", models=["sea_net", "yolo"],
                                 cache_dir=tmp_path / "cache_ray",
                                 execution=study.CellExecution(progress=False, cell_map=cell_map))
    assert len(cells(local)) == 10 and json.dumps(cells(remote)) == json.dumps(cells(local))
    md = lambda d: [l for l in (d / "simplified_sequential_cpu.md").read_text().splitlines()  # noqa: E731
                    if l.startswith("| **")]
    assert md(tmp_path / "ray") == md(tmp_path / "local")


# -- the command line, each run with its own local instance (or a cluster) ------------------------


def _start(out: Path, *extra: str, scene: Path = NUT_SCENE, episodes: int = 6, workers: int = 2,
           ray_arg: tuple[str, ...] = ("--ray",), env: dict[str, str] | None = None) -> subprocess.Popen:
    argv = [sys.executable, "-m", "hsim", "run", str(scene), "--perception", "oracle", "--episodes", str(episodes),
            "--seed", "0", "--workers", str(workers), "--out", str(out), "--json", *ray_arg, *extra]
    return subprocess.Popen(argv, cwd=REPO, env=env or _env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, start_new_session=True)


def _actors_of(pid: int) -> list[int]:
    return [p for p in _descendants(pid) if _cmdline(p).startswith("ray::EpisodeActor")]


@pytest.mark.slow
def test_sigkill_of_a_worker_after_its_first_episode_loses_no_seed(tmp_path, medium_scene) -> None:
    out = tmp_path / "run"
    proc = _start(out, scene=medium_scene, episodes=4)  # two each: the kill falls in an actor's second
    busy: list[tuple[int, int]] = []

    def an_actor_in_its_second_episode() -> bool:
        if _listed(out) < 2:  # (the cheap check first: a scan of /proc costs ~10 ms)
            return False
        busy[:] = [(a, s) for a in _actors_of(proc.pid) if (s := _open_episode(a)) is not None and s >= 2]
        return bool(busy)

    _wait_for(proc, an_actor_in_its_second_episode)
    procs = _descendants(proc.pid)
    victim, seed = busy[0]
    assert os.getpriority(os.PRIO_PROCESS, victim) == 0  # as local workers run, not at Ray's default 15
    os.kill(victim, signal.SIGKILL)
    _stdout, stderr = proc.communicate(timeout=400)
    assert proc.returncode == 0 and "Traceback" not in stderr, stderr[-3000:]
    assert f"the worker running seed {seed} died (the Ray actor died); running it again in a fresh worker" in stderr
    summary = json.loads((out / "summary.json").read_text())
    assert [e["seed"] for e in summary["episodes_list"]] == list(range(4))  # each exactly once
    assert _check_listed(summary, _timed_out) == set(range(4)) and summary["interrupted"] is False
    assert sorted(p.name for p in out.iterdir()) == sorted([".hsim.lock", "summary.json",
                                                           *[f"episode_{s}.mcap" for s in range(4)]])
    assert not list(Path("/tmp").glob(f"hsim-ray-{victim}-*"))  # its partial file: removed by the next actor
    assert not _still_alive(procs, within_s=10.0)  # the local instance is gone with the run


@pytest.mark.slow
def test_a_worker_that_dies_twice_is_recorded_as_worker_died(tmp_path, short_scene) -> None:
    out = tmp_path / "run"
    proc = _start(out, scene=short_scene, episodes=4, env=_env(**{CRASH_ENV: "1,2:1"}))
    _stdout, stderr = proc.communicate(timeout=300)
    assert proc.returncode == 0 and "Traceback" not in stderr, stderr[-3000:]
    summary = json.loads((out / "summary.json").read_text())
    by_seed = {e["seed"]: e for e in summary["episodes_list"]}
    assert sorted(by_seed) == [0, 1, 2, 3] and summary["failures_by_kind"] == {"worker_died": 1, "timeout": 3}
    assert by_seed[1]["failure_kind"] == FailureKind.WORKER_DIED.value and by_seed[1]["mcap"] is None
    assert "seed 1 is recorded as worker_died" in stderr and "seed 2 died" in stderr
    assert sorted(p.name for p in out.glob("episode_*.mcap")) == ["episode_0.mcap", "episode_2.mcap",
                                                                  "episode_3.mcap"]


@pytest.mark.slow
def test_ctrl_c_keeps_finished_episodes_marks_the_others_and_leaves_no_process(tmp_path, medium_scene) -> None:
    out = tmp_path / "run"
    proc = _start(out, scene=medium_scene, episodes=6)
    # an actor just into its second episode (seeds 0 and 1 are the first two): the stop lands inside it
    _wait_for(proc, lambda: _listed(out) >= 1 and any((_open_episode(a) or 0) >= 2 for a in _actors_of(proc.pid)))
    procs = _descendants(proc.pid)
    assert len([p for p in procs if _cmdline(p).startswith("ray::")]) >= 2
    os.killpg(proc.pid, signal.SIGINT)  # as a terminal's Ctrl-C
    _stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 130 and "Traceback" not in stderr, stderr[-3000:]
    assert stderr.strip().splitlines()[-1] == "hsim run: interrupted (SIGINT)"
    summary = json.loads((out / "summary.json").read_text())
    assert summary["interrupted"] is True and summary["interrupted_by"] == "SIGINT"
    listed = _check_listed(summary, _timed_out)
    assert listed and _interrupted_files(out, listed, "SIGINT", _timed_out)  # an in-flight episode's file, marked
    assert not list(out.glob(".*.part"))
    assert not _still_alive(procs, within_s=10.0)


def _group(pgid: int) -> list[int]:
    """The live processes of process group ``pgid``."""
    out = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                fields = d.joinpath("stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if fields[0] != "Z" and int(fields[2]) == pgid:
                out.append(int(d.name))
    return out


def _end_group(pgid: int, sig: int) -> None:
    try:
        os.killpg(pgid, sig)
    except ProcessLookupError:
        pass


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.slow
def test_a_second_node_with_its_own_temporary_folder_delivers_every_file(tmp_path, short_scene) -> None:
    """The head has no CPU, so every actor runs on the second node, whose temporary folder is its own."""
    port, node_tmp = _free_port(), tmp_path / "node2_tmp"
    node_tmp.mkdir()
    head_tmp = Path(tempfile.mkdtemp(prefix="hsim-rt-", dir="/tmp"))  # short: Ray's socket paths live under it
    address = f"127.0.0.1:{port}"
    env = _env(RAY_AUTH_MODE="token")  # Ray 2.60's token auth (~/.ray/auth_token), which a joining node also needs
    ray_bin = str(Path(sys.executable).with_name("ray"))
    nodes = [subprocess.Popen([ray_bin, "start", "--head", "--block", "--num-cpus", "0", "--port", str(port),
                               "--include-dashboard", "false", "--temp-dir", str(head_tmp),
                               "--disable-usage-stats"],
                              env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                              start_new_session=True)]
    seen: set[str] = set()
    stop = threading.Event()

    def watch() -> None:  # the episode files as they appear in the second node's temporary folder
        while not stop.is_set():
            try:
                seen.update(p.name for p in node_tmp.glob("hsim-ray-*/episode_*.mcap"))
            except OSError:  # an actor's folder removed while it was scanned: the next scan sees the rest
                pass
            time.sleep(0.02)

    try:
        time.sleep(3.0)
        nodes.append(subprocess.Popen([ray_bin, "start", "--block", "--address", address, "--num-cpus", "2",
                                       "--disable-usage-stats"],
                                      env={**env, "TMPDIR": str(node_tmp)}, stdout=subprocess.DEVNULL,
                                      stderr=subprocess.DEVNULL, start_new_session=True))
        deadline = time.time() + 60
        while time.time() < deadline:
            probe = subprocess.run([sys.executable, "-c", f"import ray; ray.init(address='{address}', "
                                    "logging_level='ERROR'); print(int(ray.cluster_resources().get('CPU', 0)))"],
                                   env=env, capture_output=True, text=True, timeout=60)
            if probe.stdout.strip().endswith("2"):
                break
            time.sleep(1.0)
        else:
            pytest.fail("the second node did not join")
        watcher = threading.Thread(target=watch, daemon=True)
        watcher.start()
        out = tmp_path / "run"
        proc = _start(out, scene=short_scene, episodes=4, ray_arg=("--ray", address), env=env)
        _stdout, stderr = proc.communicate(timeout=300)
        stop.set()
        watcher.join()
        assert proc.returncode == 0 and "Traceback" not in stderr, stderr[-3000:]
        summary = json.loads((out / "summary.json").read_text())
        assert sorted(e["seed"] for e in summary["episodes_list"]) == [0, 1, 2, 3]
        assert seen == {f"episode_{s}.mcap" for s in range(4)}  # written on the second node ...
        for e in summary["episodes_list"]:  # ... and delivered whole to --out
            assert Path(e["mcap"]) == out / f"episode_{e['seed']}.mcap"
            log = read_episode(Path(e["mcap"]), decode_images=False)
            assert log.outcome.seed == e["seed"] and not log.outcome.interrupted
        assert not list(node_tmp.glob("hsim-ray-*/*"))  # the actors removed their folders' files
    finally:
        stop.set()
        for n in reversed(nodes):  # only the process groups this test started (ray start --block leads one each)
            _end_group(n.pid, signal.SIGTERM)
        deadline = time.time() + 10
        while time.time() < deadline and any(_group(n.pid) for n in nodes):
            time.sleep(0.2)
        for n in nodes:  # (ray start --block can hang on SIGTERM)
            _end_group(n.pid, signal.SIGKILL)
            n.wait(timeout=30)
        deadline = time.time() + 30  # a process forked as its group was killed: killed in turn
        while time.time() < deadline and any(_group(n.pid) for n in nodes):
            for n in nodes:
                _end_group(n.pid, signal.SIGKILL)
            time.sleep(0.2)
        assert not any(_group(n.pid) for n in nodes)
        shutil.rmtree(head_tmp, ignore_errors=True)
