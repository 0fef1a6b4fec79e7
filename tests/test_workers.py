"""Every stop of a run with workers: SIGINT, SIGTERM, SIGKILL of the parent, a worker's death, Ctrl-C at start-up.

Real runs of ``python -m hsim run ... --workers 2`` in subprocesses, most on
the nut assembly scene with an 8 s time limit (``medium_scene``: each episode
a timeout, a third of a full one); signals are sent with ``os.kill`` once
summary.json lists a finished episode and both workers are in the next. After
each stop: the finished episodes are listed, every other episode file is
finished and marked interrupted (naming the signal), stderr has no traceback
and no process of the run is left (checked in ``/proc``). Every listed
episode, a retried one included, must have its outcome exactly: a timeout at
the limit, or on the full scene the oracle's outcome of that seed in
tests/data/golden_outcomes.json.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from hsim.errors import SignalInterrupt
from hsim.failures import FailureKind, interrupted_outcome
from hsim.log.reader import read_episode
from hsim.loop.workers import CRASH_ENV

from .conftest import NUT_SCENE, REPO, TIMED_OUT

GOLDEN = json.loads((REPO / "tests" / "data" / "golden_outcomes.json").read_text())["runs"]["oracle"]["episodes"]


# -- processes, from /proc ---------------------------------------------------------------


def _stat(pid: int) -> tuple[str, int, int] | None:
    """(state, parent pid, start time) of a process, None if there is none."""
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    fields = text[text.rindex(")") + 2:].split()
    return fields[0], int(fields[1]), int(fields[19])


def _descendants(pid: int) -> dict[int, int]:
    """{pid: start time} of every live descendant of ``pid``."""
    parents: dict[int, list[tuple[int, int]]] = {}
    for d in Path("/proc").iterdir():
        if d.name.isdigit() and (st := _stat(int(d.name))) is not None and st[0] != "Z":
            parents.setdefault(st[1], []).append((int(d.name), st[2]))
    out, todo = {}, [pid]
    while todo:
        for child, start in parents.get(todo.pop(), []):
            out[child] = start
            todo.append(child)
    return out


def _cmdline(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
    except OSError:
        return ""


def _workers_of(pid: int) -> list[int]:
    return [p for p in _descendants(pid) if "spawn_main" in _cmdline(p)]


def _open_episode(pid: int) -> int | None:
    """The seed of the episode file process ``pid`` is writing, if any (from its open files)."""
    try:
        for fd in Path(f"/proc/{pid}/fd").iterdir():
            name = os.path.basename(os.readlink(fd))
            if name.startswith("episode_") and name.endswith(".mcap"):
                return int(name[len("episode_"):-len(".mcap")])
    except (OSError, ValueError):
        pass
    return None


def _still_alive(procs: dict[int, int], within_s: float) -> list[int]:
    """The processes of ``procs`` (pid: start time) still running (not zombies) after up to ``within_s``."""
    deadline = time.time() + within_s
    while True:
        alive = [p for p, start in procs.items() if (st := _stat(p)) is not None and st[0] != "Z" and st[2] == start]
        if not alive or time.time() > deadline:
            return alive
        time.sleep(0.1)


# -- running ---------------------------------------------------------------------------------


def _env(**extra: str) -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""), **extra}


def _start(out: Path, *extra: str, scene: Path = NUT_SCENE, episodes: int = 6, workers: int = 2,
           env: dict[str, str] | None = None) -> subprocess.Popen:
    argv = [sys.executable, "-m", "hsim", "run", str(scene), "--perception", "oracle", "--episodes", str(episodes),
            "--seed", "0", "--workers", str(workers), "--out", str(out), "--json", *extra]
    return subprocess.Popen(argv, cwd=REPO, env=env or _env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, start_new_session=True)  # its own process group, as a terminal's job


def _wait_for(proc: subprocess.Popen, ready, timeout_s: float = 240.0) -> None:
    deadline = time.time() + timeout_s
    while time.time() < deadline and proc.poll() is None:
        if ready():
            return
        time.sleep(0.05)
    out, err = proc.communicate(timeout=60) if proc.poll() is not None else ("", "")
    proc.kill()
    pytest.fail(f"the run ended or stalled before the moment to stop it (rc {proc.returncode}): {err[-2000:]}")


def _both_in_an_episode(proc: subprocess.Popen, out: Path) -> bool:
    """A finished episode is listed and both workers write an episode file that is not."""
    listed = _listed_seeds(out)
    if not listed:  # (the cheap check first: a scan of /proc costs ~10 ms)
        return False
    writing = {s for w in _workers_of(proc.pid) if (s := _open_episode(w)) is not None}
    return len(writing - listed) >= 2


def _listed_seeds(out: Path) -> set[int]:
    """The seeds summary.json lists as finished so far (none while it is missing or being rewritten)."""
    try:
        return {e["seed"] for e in json.loads((out / "summary.json").read_text())["episodes_list"]}
    except (OSError, ValueError, KeyError):
        return set()


def _listed(out: Path) -> int:
    return len(_listed_seeds(out))


def _golden(seed: int) -> dict:
    """The oracle's outcome of ``seed`` on the full nut assembly scene."""
    return GOLDEN[str(seed)]


def _timed_out(_seed: int) -> dict:
    """Every seed's outcome on ``medium_scene``."""
    return TIMED_OUT


def _check_listed(summary: dict, want=_golden) -> set[int]:
    """Every listed episode is complete, not interrupted and has its outcome ``want(seed)`` (success, failure
    kind, simulated time); returns their seeds."""
    for e in summary["episodes_list"]:
        wanted = want(e["seed"])
        assert (e["success"], e["failure_kind"], e["sim_s"]) == \
            (wanted["success"], wanted["failure_kind"], wanted["sim_s"]), e["seed"]
        log = read_episode(Path(e["mcap"]), decode_images=False)
        assert log.outcome.interrupted is False and log.outcome.seed == e["seed"]
    return {e["seed"] for e in summary["episodes_list"]}


def _interrupted_files(out: Path, listed: set[int], reason: str, want=_golden) -> list[int]:
    """Seeds of the episode files summary.json does not list and that say they were interrupted for ``reason``.

    Every unlisted file must be complete (a truncated one raises) and interrupted for ``reason``, or else
    finished whole: an episode that ended in the instant of the stop, after its file was closed and before
    the run listed it.
    """
    seeds = []
    for f in sorted(out.glob("episode_*.mcap")):
        seed = int(f.stem.split("_")[1])
        if seed in listed:
            continue
        outcome = read_episode(f, decode_images=False).outcome
        assert outcome is not None and outcome.seed == seed
        if outcome.interrupted:
            assert outcome.failure_kind is FailureKind.INTERRUPTED and outcome.failure == f"interrupted ({reason})"
            seeds.append(seed)
        else:
            assert (outcome.success, outcome.failure_kind) == (want(seed)["success"], want(seed)["failure_kind"])
    return seeds


# -- the tests -----------------------------------------------------------------------------------


def test_a_signal_names_itself_in_the_outcome() -> None:
    import pickle

    exc = SignalInterrupt(signal.SIGTERM)
    assert isinstance(exc, KeyboardInterrupt) and exc.reason == "SIGTERM"
    again = pickle.loads(pickle.dumps(exc))
    assert (again.signum, again.reason) == (signal.SIGTERM, "SIGTERM")
    out = interrupted_outcome(SignalInterrupt, exc)
    assert out.interrupted and out.failure.kind is FailureKind.INTERRUPTED and out.failure.detail == "interrupted (SIGTERM)"
    assert interrupted_outcome(KeyboardInterrupt, KeyboardInterrupt()).failure.detail == "interrupted (KeyboardInterrupt)"


def test_a_stop_during_a_held_pipe_write_arrives_after_the_whole_message() -> None:
    """The log writer's pipe: a Ctrl-C that lands while ``send`` waits on a full pipe must not cut the message
    in two (the reader would then parse garbage instead of the close that follows)."""
    import multiprocessing as mp
    import threading

    from hsim.signals import restore_handlers, stop_on_signals, stops_held

    a, b = mp.Pipe()
    big = b"x" * (4 << 20)  # far over the pipe's buffer: the send waits for the reader
    got: list[bytes] = []
    reader = threading.Thread(target=lambda: (time.sleep(0.5), got.append(b.recv_bytes())), daemon=True)
    previous = stop_on_signals((signal.SIGUSR2,))
    try:
        reader.start()
        threading.Timer(0.1, os.kill, (os.getpid(), signal.SIGUSR2)).start()  # while the send waits
        with pytest.raises(SignalInterrupt):
            with stops_held((signal.SIGUSR2,)):
                a.send_bytes(big)
                assert not got  # the reader only starts after the signal was sent
    finally:
        restore_handlers(previous)
    reader.join(10.0)
    assert got == [big]


class _StartThatIsInterrupted:
    """A process whose start receives a Ctrl-C sent to the whole process (as a terminal sends it)."""

    def start(self) -> None:
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(0.3)  # (the thread that dequeues it has long run its C handler by now)


def test_a_ctrl_c_while_a_child_starts_is_delivered_after_the_start_with_other_threads_about() -> None:
    """The main thread blocks stops for the start; another thread of the process (numpy's, EGL's) then dequeues
    the Ctrl-C. When the parent also ignored SIGINT for the child to inherit, that thread discarded it and the run
    went on (a CI run of test_ctrl_c_during_start_up...[1] exited 0)."""
    import threading

    from hsim.signals import restore_handlers, start_quietly, stop_on_signals

    idle = threading.Event()
    other = threading.Thread(target=idle.wait, daemon=True)  # a thread that does not block SIGINT
    other.start()
    previous = stop_on_signals()
    try:
        with pytest.raises(SignalInterrupt) as caught:
            start_quietly(_StartThatIsInterrupted())
        assert caught.value.signum == signal.SIGINT
    finally:
        restore_handlers(previous)
        idle.set()


def _blocked_signals(conn) -> None:
    mask = int(next(line for line in open("/proc/self/status") if line.startswith("SigBlk:")).split()[1], 16)
    conn.send({s for s in (signal.SIGINT, signal.SIGTERM) if mask >> (s - 1) & 1})


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_a_quietly_started_child_boots_with_the_stops_blocked() -> None:
    import multiprocessing as mp

    from hsim.signals import start_quietly

    a, b = mp.Pipe()
    child = mp.get_context("spawn").Process(target=_blocked_signals, args=(b,))
    start_quietly(child)
    assert a.poll(60) and a.recv() == {signal.SIGINT, signal.SIGTERM}
    child.join(30)
    assert signal.SIGINT not in signal.pthread_sigmask(signal.SIG_BLOCK, set())  # the parent's mask is back


@pytest.mark.slow
@pytest.mark.parametrize("signame, to_group", [("SIGINT", True), ("SIGTERM", False)])
def test_sigint_and_sigterm_with_workers_keep_finished_episodes_and_close_the_others(tmp_path, medium_scene,
                                                                                  signame, to_group) -> None:
    """SIGINT as a terminal's Ctrl-C sends it (to the whole process group), SIGTERM as ``kill`` does (to the parent)."""
    out = tmp_path / "run"
    proc = _start(out, scene=medium_scene)
    _wait_for(proc, lambda: _both_in_an_episode(proc, out))
    procs = _descendants(proc.pid)
    sig = getattr(signal, signame)
    os.killpg(proc.pid, sig) if to_group else os.kill(proc.pid, sig)
    _stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 130 and "Traceback" not in stderr, stderr[-3000:]
    assert stderr.strip().splitlines()[-1] == f"hsim run: interrupted ({signame})"
    summary = json.loads((out / "summary.json").read_text())
    assert summary["interrupted"] is True and summary["interrupted_by"] == signame
    listed = _check_listed(summary, _timed_out)
    assert listed and _interrupted_files(out, listed, signame, _timed_out)
    assert not _still_alive(procs, within_s=5.0)


@pytest.mark.slow
def test_sigkill_of_the_parent_leaves_no_process_and_finished_files(tmp_path, medium_scene) -> None:
    out = tmp_path / "run"
    proc = _start(out, scene=medium_scene)
    _wait_for(proc, lambda: _both_in_an_episode(proc, out))
    procs = _descendants(proc.pid)
    assert len(_workers_of(proc.pid)) == 2
    os.kill(proc.pid, signal.SIGKILL)
    _stdout, stderr = proc.communicate(timeout=60)  # (returns once the workers, which share its stderr, are gone)
    assert proc.returncode == -signal.SIGKILL
    assert not _still_alive(procs, within_s=5.0)
    assert "Traceback" not in stderr and "BrokenPipeError" not in stderr, stderr[-3000:]
    summary = json.loads((out / "summary.json").read_text())
    listed = _check_listed(summary, _timed_out)
    assert listed and _interrupted_files(out, listed, "the run's main process died", _timed_out)


@pytest.mark.slow
def test_a_worker_killed_mid_episode_has_its_episode_run_again(tmp_path, medium_scene) -> None:
    out = tmp_path / "run"
    proc = _start(out, scene=medium_scene, episodes=4)
    busy: list[tuple[int, int]] = []  # (worker, the seed whose file it writes)

    def a_worker_just_into_its_second_episode() -> bool:  # (not one about to end its first)
        if _listed(out) < 1:  # (the cheap check first: a scan of /proc costs ~10 ms)
            return False
        busy[:] = [(w, s) for w in _workers_of(proc.pid) if (s := _open_episode(w)) is not None and s >= 2]
        return bool(busy)

    _wait_for(proc, a_worker_just_into_its_second_episode)
    victim, seed = busy[0]
    os.kill(victim, signal.SIGKILL)
    _stdout, stderr = proc.communicate(timeout=300)
    assert proc.returncode == 0 and "Traceback" not in stderr, stderr[-3000:]
    assert f"the worker running seed {seed} died (killed by SIGKILL); running it again in a fresh worker" in stderr
    summary = json.loads((out / "summary.json").read_text())
    assert _check_listed(summary, _timed_out) == {0, 1, 2, 3} and summary["interrupted"] is False


@pytest.mark.slow
def test_a_worker_that_dies_twice_records_worker_died_and_the_run_goes_on(tmp_path, short_scene) -> None:
    """Seed 1 kills its worker on every try, seed 2 on its first only (the test hook ``HSIM_TEST_CRASH_SEEDS``)."""
    out = tmp_path / "run"
    proc = _start(out, scene=short_scene, episodes=4, env=_env(**{CRASH_ENV: "1,2:1"}))
    _stdout, stderr = proc.communicate(timeout=300)
    assert proc.returncode == 0 and "Traceback" not in stderr, stderr[-3000:]
    summary = json.loads((out / "summary.json").read_text())
    by_seed = {e["seed"]: e for e in summary["episodes_list"]}
    assert sorted(by_seed) == [0, 1, 2, 3] and summary["interrupted"] is False
    died = by_seed[1]
    assert died["failure_kind"] == FailureKind.WORKER_DIED.value and died["success"] is False
    assert "(exit code 1, exit code 1)" in died["failure"] and died["mcap"] is None
    assert summary["failures_by_kind"] == {"worker_died": 1, "timeout": 3}
    for seed in (0, 2, 3):  # seed 2's second try is an ordinary episode, like the others
        e = by_seed[seed]
        assert e["failure_kind"] == "timeout" and e["sim_s"] == by_seed[0]["sim_s"]
        log = read_episode(Path(e["mcap"]), decode_images=False)
        assert log.outcome.interrupted is False and log.outcome.seed == seed
    assert "the worker running seed 2 died (exit code 1); running it again in a fresh worker" in stderr
    assert "seed 1 is recorded as worker_died" in stderr


@pytest.mark.slow
@pytest.mark.parametrize("workers", [1, 2])
def test_ctrl_c_during_start_up_prints_no_traceback_and_leaves_a_summary(tmp_path, workers) -> None:
    """Ctrl-C while the log writer (one worker) or the workers are still starting."""
    out = tmp_path / "run"
    proc = _start(out, episodes=2, workers=workers)
    _wait_for(proc, lambda: (out / ".hsim.lock").exists() and len(_workers_of(proc.pid)) >= 1)
    procs = _descendants(proc.pid)
    os.killpg(proc.pid, signal.SIGINT)
    _stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 130 and "Traceback" not in stderr, stderr[-3000:]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["interrupted"] is True and summary["interrupted_by"] == "SIGINT" and summary["episodes"] == 0
    assert not _still_alive(procs, within_s=5.0)


@pytest.mark.slow
def test_sigterm_of_a_serial_run_is_recorded_as_sigterm(tmp_path) -> None:
    out = tmp_path / "run"
    proc = _start(out, episodes=2, workers=1)
    _wait_for(proc, lambda: (out / "episode_0.mcap").exists())
    time.sleep(1.0)  # into the episode
    procs = _descendants(proc.pid)
    os.kill(proc.pid, signal.SIGTERM)
    _stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 130 and "Traceback" not in stderr, stderr[-3000:]
    assert stderr.strip().splitlines()[-1] == "hsim run: interrupted (SIGTERM)"
    summary = json.loads((out / "summary.json").read_text())
    assert summary["interrupted"] is True and summary["interrupted_by"] == "SIGTERM"
    assert _interrupted_files(out, _check_listed(summary), "SIGTERM")
    assert not _still_alive(procs, within_s=5.0)
