"""Bad input everywhere: one line on stderr, exit code 2, no traceback, across every command and file format.

One corpus, built here from the project's real files: the task json, a
calibration file, a checkpoint, an episode MCAP and a run's summary.json,
each also truncated and bit-flipped (seeded), plus hand-made cases (random
bytes, NaN, out-of-range values, outputs that cannot be written). Most cases
call the CLI's ``main(argv)`` in this process (what ``python -m hsim`` runs,
minus the interpreter start-up); a handful run ``python -m hsim`` for real.
"""

from __future__ import annotations

import fcntl
import json
import os
import random
import shutil
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest
import torch

from hsim.cli import main

from .conftest import NUT_SCENE, REPO

CHECKPOINT = REPO / "scenes" / "nut_assembly.seanet.pt"


@dataclass(frozen=True)
class Case:
    name: str
    argv: tuple[str, ...]
    subprocess: bool = False
    expect: str = ""  # a fragment of the one line: the error is the one meant, not another


def _flip(data: bytes, rng: random.Random, n: int = 8, lo: int = 0, hi: int | None = None) -> bytes:
    b = bytearray(data)
    hi = len(b) if hi is None else hi
    for _ in range(n):
        i = rng.randrange(lo, hi)
        b[i] ^= 1 << rng.randrange(8)
    return bytes(b)


def _scene_with_task(root: Path, name: str, task: bytes | str) -> Path:
    """A copy of the nut assembly scene whose task file is ``task``."""
    folder = root / name
    folder.mkdir(parents=True)
    scene = folder / "nut_assembly.xml"
    shutil.copyfile(NUT_SCENE, scene)
    (folder / "nut_assembly.task.json").write_bytes(task.encode() if isinstance(task, str) else task)
    return scene


def _task_with(raw: dict, path: tuple, value) -> str:
    d = json.loads(json.dumps(raw))
    node = d
    for key in path[:-1]:
        node = node[key]
    node[path[-1]] = value
    return json.dumps(d, allow_nan=True)


@dataclass(frozen=True)
class Corpus:
    """The bad-input cases and the real files they were made from (by name)."""

    cases: list[Case]
    originals: dict[str, bytes]


@pytest.fixture(scope="module")
def corpus(tmp_path_factory) -> Corpus:
    from hsim.loop import RunConfig, run_episodes
    from hsim.scene import load

    root = tmp_path_factory.mktemp("bad_input")
    rng = random.Random(14)
    task_text = (REPO / "scenes" / "nut_assembly.task.json").read_text()
    raw = json.loads(task_text)
    cases: list[Case] = []

    # -- task json ------------------------------------------------------------------
    def task_case(name: str, task: bytes | str, subprocess: bool = False) -> None:
        cases.append(Case(f"task: {name}", ("scene", str(_scene_with_task(root, name, task))), subprocess,
                          expect=f"{name}/nut_assembly.task.json: "))

    task_case("random bytes", rng.randbytes(2000), subprocess=True)
    task_case("empty", b"")
    task_case("truncated", task_text[: len(task_text) // 2])
    task_case("bit-flipped", _flip(task_text.encode(), rng, n=12))
    task_case("a list", "[1, 2, 3]")
    task_case("time_limit_s NaN", _task_with(raw, ("time_limit_s",), float("nan")), subprocess=True)
    task_case("time_limit_s Infinity", _task_with(raw, ("time_limit_s",), float("inf")))
    task_case("1e999 (an overflow to infinity)", _task_with(raw, ("table", "top_z_m"), 987.654321).replace("987.654321", "1e999"))
    task_case("init_qpos NaN", _task_with(raw, ("robot", "init_qpos", 3), float("nan")))
    task_case("init_qpos out of range", _task_with(raw, ("robot", "init_qpos", 3), 10.0))
    task_case("camera 100000 px wide", _task_with(raw, ("camera", "width"), 100000), subprocess=True)
    task_case("camera width a string", _task_with(raw, ("camera", "width"), "wide"))
    task_case("objects not a list", _task_with(raw, ("objects",), 7))

    # -- calibration -------------------------------------------------------------------
    import mujoco

    scene = load(NUT_SCENE)
    data = mujoco.MjData(scene.model)
    mujoco.mj_forward(scene.model, data)
    good_cal = scene.camera_model(data).save(root / "good_calibration.yaml")
    cal_text = good_cal.read_bytes()
    for name, content in [("random bytes", rng.randbytes(3000)), ("empty", b""),
                          ("garbage text", b"this is not a calibration\n{[}]: ::\n"),
                          ("truncated", cal_text[: len(cal_text) // 2]),
                          ("bit-flipped", _flip(cal_text, rng, n=16)),
                          ("xml garbage", b"<?xml version='1.0'?><opencv_storage><camera_matrix>1 2</opencv")]:
        path = root / f"calibration_{name.replace(' ', '_')}.yaml"
        path.write_bytes(content)
        cases.append(Case(f"calibration: {name}", ("scene", str(NUT_SCENE), "--calibration", str(path)),
                          subprocess=name == "random bytes", expect=f"calibration file {path}"))

    # -- checkpoint ----------------------------------------------------------------------
    blob = torch.load(CHECKPOINT, map_location="cpu", weights_only=True)
    ckpt_bytes = CHECKPOINT.read_bytes()

    def ckpt_case(name: str, content: dict | bytes, subprocess: bool = False) -> None:
        path = root / f"checkpoint_{name.replace(' ', '_')}.pt"
        if isinstance(content, bytes):
            path.write_bytes(content)
        else:
            torch.save(content, path)
        cases.append(Case(f"checkpoint: {name}", ("run", str(NUT_SCENE), "--checkpoint", str(path), "--episodes", "1",
                                                  "--no-log", "--out", str(root / f"run_{path.stem}")), subprocess,
                          expect=str(path)))

    ckpt_case("only a format key", {"format": blob["format"]}, subprocess=True)
    ckpt_case("missing state_dict", {k: v for k, v in blob.items() if k != "state_dict"})
    sd = dict(blob["state_dict"])
    first = next(iter(sd))
    ckpt_case("missing weight", {**blob, "state_dict": {k: v for k, v in sd.items() if k != first}})
    ckpt_case("shape mismatch", {**blob, "state_dict": {**sd, first: torch.zeros(3, 3)}})
    ckpt_case("unknown kind", {**blob, "kind": "nonsense"})
    ckpt_case("random bytes", rng.randbytes(5000))
    ckpt_case("truncated", ckpt_bytes[: len(ckpt_bytes) // 2])
    ckpt_case("bit-flipped header", _flip(ckpt_bytes, rng, n=4, hi=4))
    ckpt_case("bit-flipped directory", _flip(ckpt_bytes, rng, n=8, lo=len(ckpt_bytes) - 22))

    # -- MCAP and summary.json -------------------------------------------------------------
    short = _scene_with_task(root, "short_episode", _task_with(raw, ("time_limit_s",), 0.3))
    run_dir = root / "run"
    run_episodes(RunConfig(scene=short, perception="oracle", episodes=1, seed=0, out_dir=run_dir, log_process=False),
                 progress=False)
    mcap = (run_dir / "episode_0.mcap").read_bytes()
    summary = (run_dir / "summary.json").read_bytes()
    originals = {"episode_0.mcap": mcap, "summary.json": summary, "calibration.yaml": cal_text,
                 "checkpoint.pt": ckpt_bytes}

    def folder_case(name: str, files: dict[str, bytes], subprocess: bool = False, argv: tuple[str, ...] = ()) -> None:
        folder = root / f"folder_{name.replace(' ', '_')}"
        folder.mkdir()
        for fname, content in files.items():
            (folder / fname).write_bytes(content)
        cases.append(Case(f"inspect: {name}", ("inspect", str(folder), *argv), subprocess,
                          expect="summary.json: "))

    def mcap_case(name: str, content: bytes, subprocess: bool = False) -> None:
        path = root / f"episode_{name.replace(' ', '_')}.mcap"
        path.write_bytes(content)
        cases.append(Case(f"inspect: mcap {name}", ("inspect", str(path)), subprocess, expect=f"{path}: "))

    mcap_case("truncated", mcap[: len(mcap) // 2], subprocess=True)
    mcap_case("truncated to the magic", mcap[:8])
    mcap_case("empty", b"")
    mcap_case("random bytes", rng.randbytes(4000))
    mcap_case("bit-flipped magic", _flip(mcap, rng, n=3, hi=8))
    mcap_case("bit-flipped footer", _flip(mcap, rng, n=6, lo=len(mcap) - 40))
    mcap_case("bit-flipped summary section", _flip(mcap, rng, n=30, lo=len(mcap) - 2000))
    folder_case("binary summary.json", {"summary.json": rng.randbytes(500)}, subprocess=True)
    folder_case("truncated summary.json", {"summary.json": summary[: len(summary) // 2]})
    folder_case("bit-flipped summary.json", {"summary.json": b"\x00" + summary[1:]})
    folder_case("summary.json a list", {"summary.json": b"[1, 2]"})
    empty = root / "not_a_run"
    empty.mkdir()
    no_list = root / "report_no_list"
    no_list.mkdir()
    (no_list / "summary.json").write_text(json.dumps({"episodes_list": 3}))
    cases += [
        Case("report: binary summary.json", ("report", str(root / "folder_binary_summary.json")), subprocess=True,
             expect="summary.json: "),
        Case("report: truncated summary.json", ("report", str(root / "folder_truncated_summary.json")),
             expect="summary.json: "),
        Case("report: episodes_list not a list", ("report", str(no_list)), expect="episodes_list"),
        Case("report: a folder without summary.json", ("report", str(empty)), expect="no summary.json"),
        Case("report: no such folder", ("report", str(root / "missing_run")), expect="no such folder"),
        Case("report --out x.txt", ("report", str(run_dir), "--out", str(root / "x.txt")), expect="must end in .html"),
        Case("inspect --foxglove-layout x.txt", ("inspect", str(run_dir / "episode_0.mcap"), "--foxglove-layout",
                                                 str(root / "x.txt")), expect="must end in .json"),
    ]
    cases.append(Case("run --resume: binary summary.json",
                      ("run", str(short), "--perception", "oracle", "--episodes", "1", "--seed", "0", "--resume",
                       "--out", str(root / "folder_binary_summary.json")), expect="cannot resume"))

    # -- outputs that cannot be written (checked before any work) ---------------------------
    a_file = root / "a_file"
    a_file.write_text("x")
    demos = root / "demos"
    demos.mkdir()
    ep = str(run_dir / "episode_0.mcap")
    run = ("run", str(short), "--perception", "oracle", "--episodes", "1", "--no-log")
    cases += [
        Case("train --out under a file", ("train", str(NUT_SCENE), "--demos", str(demos), "--out",
                                          str(a_file / "model.pt")), subprocess=True, expect="is a file, not a folder"),
        Case("train --out a folder", ("train", str(NUT_SCENE), "--demos", str(demos), "--out", str(root)), expect="it is a folder"),
        Case("run --out an existing file", (*run, "--out", str(a_file)), expect="is a file, not a folder"),
        Case("run --out under a file", (*run, "--out", str(a_file / "run")), expect="is a file, not a folder"),
        Case("run --out under /proc", (*run, "--out", "/proc/hsim_cannot_be_here/run"), subprocess=True,
             expect="cannot make run folder /proc/"),
        Case("run --out a folder of another run", (*run[:-1], "--out", str(run_dir)), expect="another run's episodes"),
        Case("collect --out a folder of another run", ("collect", str(short), "--episodes", "1", "--out",
                                                        str(run_dir)), expect="another run's episodes"),
        Case("scene --render x.txt", ("scene", str(NUT_SCENE), "--render", str(root / "x.txt")),
             expect="must end in .png"),
        Case("scene --render under a file", ("scene", str(NUT_SCENE), "--render", str(a_file / "x.png")),
             expect="is a file, not a folder"),
        Case("inspect --frames under a file", ("inspect", ep, "--frames", str(a_file / "frames")),
             expect="is a file, not a folder"),
        Case("inspect --video x.avi", ("inspect", ep, "--video", str(root / "x.avi")), expect="must end in .mp4"),
        Case("calibrate --out under a file", ("calibrate", str(NUT_SCENE), "--out", str(a_file / "c.yaml")),
             expect="is a file, not a folder"),
    ]
    if os.geteuid() != 0:  # root writes into read-only folders
        ro = root / "read_only"
        ro.mkdir()
        ro.chmod(0o555)
        cases.append(Case("run --no-log into a read-only folder", (*run, "--out", str(ro)), expect="not writable"))
    return Corpus(cases, originals)


def _subprocess(argv: tuple[str, ...]) -> tuple[int, str]:
    env = {**os.environ, "PYTHONPATH": str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    p = subprocess.run([sys.executable, "-m", "hsim", *argv], cwd=REPO, capture_output=True, text=True, timeout=120,
                       env=env, check=False)
    return p.returncode, p.stderr


def _in_process(argv: tuple[str, ...], capsys) -> tuple[int, str]:
    capsys.readouterr()
    try:
        code = main(list(argv))
    except BaseException as exc:  # noqa: BLE001 - what escaped main is the failure to report
        import traceback

        return -1, capsys.readouterr().err + "Traceback (in process)\n" + "".join(
            traceback.format_exception_only(type(exc), exc))
    return code, capsys.readouterr().err


def test_every_bad_input_is_one_line_and_exit_2(corpus, capsys) -> None:
    assert sum(c.subprocess for c in corpus.cases) >= 8
    wrong = []
    for case in corpus.cases:
        code, err = _subprocess(case.argv) if case.subprocess else _in_process(case.argv, capsys)
        lines = [ln for ln in err.splitlines() if ln.strip() and "it/s]" not in ln]
        if code != 2 or len(lines) != 1 or "Traceback" in err or not lines[0].startswith("hsim "):
            wrong.append(f"{case.name}: exit {code}, stderr {err.strip()[-400:]!r}")
        elif case.expect not in lines[0]:
            wrong.append(f"{case.name}: {lines[0]!r} lacks {case.expect!r}")
    assert not wrong, "\n".join(wrong)


def test_a_locked_run_folder_is_refused_with_the_holders_pid(tmp_path, capsys) -> None:
    from hsim.loop.folder import LOCK_FILE

    out = tmp_path / "run"
    out.mkdir()
    with open(out / LOCK_FILE, "w") as f:
        fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        f.write("4242\n")
        f.flush()
        code, err = _in_process(("run", str(NUT_SCENE), "--perception", "oracle", "--no-log", "--out", str(out)), capsys)
    assert code == 2 and err.count("\n") == 1 and "another run (pid 4242)" in err


def test_fuzzed_task_json_never_ends_in_a_traceback(tmp_path) -> None:
    """Seeded random mutations of the real task file: each loads, or fails as an HsimError (one line)."""
    from hsim.errors import HsimError
    from hsim.scene import load

    raw = json.loads((REPO / "scenes" / "nut_assembly.task.json").read_text())
    rng = random.Random(1414)
    values = [None, True, -1, 0, 1e308, -1e-9, 10**30, "", "x" * 50, [], {}, [1, 2], {"a": 1}]
    folder = tmp_path / "fuzz"
    scene = _scene_with_task(tmp_path, "fuzz", "{}")
    rejected = 0
    for i in range(60):
        d = json.loads(json.dumps(raw))
        for _ in range(rng.randint(1, 3)):
            node, key = d, None
            for _depth in range(6):  # walk to a random leaf (or stop early)
                keys = list(node) if isinstance(node, dict) else list(range(len(node)))
                if not keys:
                    key = None
                    break
                key = rng.choice(keys)
                if not isinstance(node[key], (dict, list)) or rng.random() < 0.2:
                    break
                node = node[key]
            if key is None:
                continue
            if isinstance(node, dict) and rng.random() < 0.25:
                del node[key]
            else:
                node[key] = rng.choice(values)
        (folder / "nut_assembly.task.json").write_text(json.dumps(d))
        try:
            load(scene)
        except HsimError as exc:
            assert "\n" not in str(exc), f"mutation {i}: a multi-line message {exc!s:.200}"
            rejected += 1
    assert rejected >= 30  # most mutations break something the loader must notice


def test_bit_flips_of_every_format_are_read_or_refused_in_one_line(corpus, tmp_path) -> None:
    """Seeded bit flips of an MCAP file, a summary.json, a calibration file and a checkpoint: each is read
    (a flip the format cannot notice) or refused as an HsimError of one line, never another exception."""
    import mujoco

    from hsim.scene.camera import perception_camera
    from hsim.errors import HsimError
    from hsim.tools.inspect_log import inspect_path
    from hsim.policies.checkpoints import load_for_task
    from hsim.scene import load

    rng = random.Random(4141)
    scene = load(NUT_SCENE)
    data = mujoco.MjData(scene.model)
    mujoco.mj_forward(scene.model, data)
    folder = tmp_path / "flipped"
    folder.mkdir()
    readers = {
        "episode_0.mcap": (60, lambda p: inspect_path(p)),
        "summary.json": (30, lambda p: inspect_path(p.parent)),
        "calibration.yaml": (40, lambda p: perception_camera(scene, data, p)),
        "checkpoint.pt": (8, lambda p: load_for_task(p, scene.task, "sea_net", {})),
    }
    refused = {}
    for name, (n, read) in readers.items():
        original = corpus.originals[name]
        path = folder / name
        refused[name] = 0
        for _ in range(n):
            path.write_bytes(_flip(original, rng, n=rng.choice([1, 4, 16])))
            try:
                read(path)
            except HsimError as exc:
                assert "\n" not in str(exc), f"{name}: {exc!s:.300}"
                refused[name] += 1
        path.unlink()
    assert refused["episode_0.mcap"] > 0 and refused["summary.json"] > 0 and refused["calibration.yaml"] > 0
    assert refused["checkpoint.pt"] >= 6  # a flipped weight breaks a CRC-32 of the archive: refused, not loaded
