"""Training that survives a stop: the periodic state, a resume to the same end, refusals by fingerprint.

The training loop and the state file are exercised on tiny synthetic frames (32x32, width 0.125, 20 steps, one
torch thread); ``hsim train``'s own path (Ctrl-C, the state beside the checkpoint, its removal, the refusals) with
the demonstrations' rendering replaced by the same frames.
"""

from __future__ import annotations

import errno
import subprocess
import sys
from dataclasses import replace
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from hsim.errors import TrainStateError
from perception.data.keypoint_data import KeypointDataset
from perception.learning.task_training import TaskTrainConfig, train_on_task
from perception.learning.train_state import TrainState, load_train_state, save_train_state

from .conftest import NUT_SCENE, REPO

SUBTASKS = [[0], [1]]  # two sub-tasks, each with one keypoint; class 2 is done
CONFIG = TaskTrainConfig(view="camera", channels=("rgb",), width=0.125, steps=20, eval_every=5, patience=0,
                         val_stride=1, batch_size=4, lr=3e-3, max_shift_px=2, gripper_input=False, num_threads=1,
                         progress=False)


def _frames(n: int, seed: int, k: int = 3, classes: int = 3, size: int = 32) -> KeypointDataset:
    """A bright dot per keypoint, one colour channel each: learnable in a few steps."""
    rng = np.random.default_rng(seed)
    uv = rng.uniform(6, size - 7, (n, k, 2)).round().astype(np.float32)
    images = np.zeros((n, size, size, 3), np.uint8)
    for i in range(n):
        for j in range(k):
            u, v = uv[i, j].astype(int)
            images[i, v - 1:v + 2, u - 1:u + 2, j % 3] = 255
    return KeypointDataset(images, uv, rng.integers(0, classes, n).astype(np.int64), np.ones((n, k), bool),
                           np.arange(n, dtype=np.int64) // 4, tuple(f"k{j}" for j in range(k)))


def _same_weights(a: dict, b: dict) -> bool:
    return a.keys() == b.keys() and all(torch.equal(a[key], b[key]) for key in a)


def _stop_after(path: Path, stop_at: int):
    """An on_state that saves every state, and stops (as Ctrl-C would) on reaching ``stop_at``, before saving it."""
    def on_state(state: TrainState) -> None:
        if state.step >= stop_at:
            raise KeyboardInterrupt
        save_train_state(path, state)
    return on_state


def test_resumed_training_ends_with_the_weights_of_an_uninterrupted_one(tmp_path) -> None:
    train, val = _frames(12, 0), _frames(6, 1)
    full = train_on_task(train, val, SUBTASKS, CONFIG)
    path = tmp_path / "x.train-state.pt"
    with pytest.raises(KeyboardInterrupt):  # stopped at step 15: steps 11-15 are lost and must be redone alike
        train_on_task(train, val, SUBTASKS, CONFIG, on_state=_stop_after(path, 15))
    state = load_train_state(path)
    assert state.step == 10 and state.steps == 20 and len(state.history) == 2
    resumed = train_on_task(train, val, SUBTASKS, CONFIG, resume=state)
    assert resumed.resumed_from_step == 10
    # the same thread count on CPU: bit-identical weights, and the same kept step, metrics and history
    assert _same_weights(full.model.state_dict(), resumed.model.state_dict())
    assert resumed.best_step == full.best_step
    np.testing.assert_equal(resumed.history, full.history)
    np.testing.assert_equal(resumed.best.as_dict(), full.best.as_dict())
    # and the loop changed something at all (a resume that ignored its state could not pass the above by luck)
    fresh = train_on_task(train, val, SUBTASKS, replace(CONFIG, steps=20, seed=1))
    assert not _same_weights(full.model.state_dict(), fresh.model.state_dict())


def test_resume_from_a_state_of_another_length_is_refused(tmp_path) -> None:
    train = _frames(8, 0)
    path = tmp_path / "s.pt"
    with pytest.raises(KeyboardInterrupt):
        train_on_task(train, None, SUBTASKS, CONFIG, on_state=_stop_after(path, 10))
    with pytest.raises(ValueError, match="step 5 of 20, this training has 40 steps"):
        train_on_task(train, None, SUBTASKS, replace(CONFIG, steps=40), resume=load_train_state(path))


def test_train_state_is_written_atomically_and_read_back_only_when_intact(tmp_path, monkeypatch) -> None:
    train = _frames(8, 0)
    path = tmp_path / "s.pt"
    states: list[TrainState] = []
    train_on_task(train, None, SUBTASKS, replace(CONFIG, steps=10), on_state=states.append)
    assert [s.step for s in states] == [5]  # every eval_every steps but the last
    save_train_state(path, states[0])
    back = load_train_state(path)
    assert back.step == 5 and _same_weights(back.model, states[0].model)
    assert back.numpy_rng == states[0].numpy_rng and np.array_equal(back.order, states[0].order)
    assert list(tmp_path.iterdir()) == [path]  # no temporary file left
    # a write that fails (a full disk) leaves the previous state as it was, and no temporary file
    before = path.read_bytes()
    real_save = torch.save

    def failing_save(obj, f, *a, **kw):
        real_save(obj, f, *a, **kw)
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(torch, "save", failing_save)
    with pytest.raises(OSError, match="No space"):
        save_train_state(path, replace(states[0], step=7))
    monkeypatch.undo()
    assert path.read_bytes() == before and list(tmp_path.iterdir()) == [path]
    # damaged, foreign or incomplete files are refused with a reason
    (tmp_path / "junk.pt").write_bytes(b"\x00" * 100)
    with pytest.raises(ValueError, match="not a torch checkpoint"):
        load_train_state(tmp_path / "junk.pt")
    torch.save({"format": "hsim-pick-model-1"}, tmp_path / "other.pt")
    with pytest.raises(ValueError, match="not an hsim training state"):
        load_train_state(tmp_path / "other.pt")
    torch.save({"format": "hsim-train-state-1", "plain": "{}"}, tmp_path / "part.pt")
    with pytest.raises(ValueError, match="incomplete"):
        load_train_state(tmp_path / "part.pt")


# -- hsim train's own path -----------------------------------------------------------------------------


def test_fingerprint_names_what_differs(tmp_path) -> None:
    from hsim.demos.train_state import check_fingerprint, input_fingerprint

    scene = tmp_path / "s.xml"
    scene.write_text("<mujoco/>")
    scene.with_suffix(".task.json").write_text("{}")
    demos = [tmp_path / "episode_0.mcap", tmp_path / "episode_1.mcap"]
    for i, d in enumerate(demos):
        d.write_bytes(bytes([i]) * 10)
    request = SimpleNamespace(scene=scene, max_demos=None, frame_stride=2, appearances=4, val_fraction=0.2,
                              turn_objects=True, window_s=0.3)
    base = input_fingerprint(request, CONFIG, demos)
    path = Path("x.train-state.pt")
    check_fingerprint(path, base, base)
    # the thread count and the progress bars are no part of the recipe
    assert input_fingerprint(request, replace(CONFIG, num_threads=2, progress=True), demos) == base
    for changed, what in [
        (input_fingerprint(request, replace(CONFIG, lr=1e-3), demos), "other training settings"),
        (input_fingerprint(SimpleNamespace(**{**vars(request), "appearances": 1}), CONFIG, demos), "settings"),
        (input_fingerprint(request, CONFIG, demos[:1]), "other demonstrations"),
    ]:
        with pytest.raises(TrainStateError, match=what):
            check_fingerprint(path, base, changed)
    demos[1].write_bytes(b"\x07" * 10)  # same name, other bytes
    with pytest.raises(TrainStateError, match="other demonstrations"):
        check_fingerprint(path, base, input_fingerprint(request, CONFIG, demos))
    scene.with_suffix(".task.json").write_text('{"time_limit_s": 1}')
    with pytest.raises(TrainStateError, match="another scene or task file"):
        check_fingerprint(path, base, input_fingerprint(request, CONFIG, demos))
    with pytest.raises(TrainStateError, match="come out differently"):
        check_fingerprint(path, {**base, "images": "a"}, {**base, "images": "b"})


@pytest.fixture
def fake_demos(tmp_path, monkeypatch):
    """``train_from_demos`` on synthetic frames of the nut task's shape (6 keypoints, 5 classes), two fake demo files."""
    import hsim.demos.train as train_mod

    demos = tmp_path / "demos"
    demos.mkdir()
    for i in range(2):
        (demos / f"episode_{i}.mcap").write_bytes(bytes([i]) * 64)
    train, val = _frames(12, 0, k=6, classes=5), _frames(6, 1, k=6, classes=5)
    monkeypatch.setattr(train_mod, "_succeeded", lambda path: True)
    monkeypatch.setattr(train_mod, "render_training_sets", lambda *a, **kw: ([], train, {"default": val}))
    monkeypatch.setattr(train_mod, "label_report", lambda demos: {"frames": 18, "segmentation_agreement": 1.0})
    return demos


def test_hsim_train_stopped_then_resumed_writes_the_same_checkpoint(tmp_path, fake_demos, monkeypatch) -> None:
    import perception.learning.train_state as state_mod
    from hsim.demos.train import TrainInterrupted, TrainRequest, train_from_demos
    from hsim.demos.train_state import train_state_path
    from perception.learning.training import load_checkpoint

    config = replace(CONFIG, view="camera")
    ref = train_from_demos(TrainRequest(NUT_SCENE, demos=fake_demos, out=tmp_path / "ref.pt"), config, False)
    assert not train_state_path(tmp_path / "ref.pt").exists()  # removed once the checkpoint is written
    out = tmp_path / "b" / "seanet.pt"
    state_path = train_state_path(out)
    assert state_path == tmp_path / "b" / "seanet.train-state.pt"
    real_save = state_mod.save_train_state

    def save_then_stop(path, state):
        real_save(path, state)
        if state.step == 10:
            raise KeyboardInterrupt  # Ctrl-C right after the state of step 10 was kept

    monkeypatch.setattr(state_mod, "save_train_state", save_then_stop)
    request = TrainRequest(NUT_SCENE, demos=fake_demos, out=out)
    with pytest.raises(TrainInterrupted, match=r"state of step 10 of 20 is kept in .*seanet\.train-state\.pt: run "
                                               r"the same command with --resume"):
        train_from_demos(request, config, False)
    monkeypatch.setattr(state_mod, "save_train_state", real_save)
    assert state_path.exists() and not out.exists()
    # a fresh training refuses to overwrite it; a resume with other settings is refused, and keeps it
    with pytest.raises(TrainStateError, match="unfinished training's state: continue it with --resume"):
        train_from_demos(request, config, False)
    with pytest.raises(TrainStateError, match="other training settings"):
        train_from_demos(replace(request, resume=True), replace(config, lr=1e-2), False)
    with pytest.raises(TrainStateError, match="other training settings"):
        train_from_demos(replace(request, resume=True, frame_stride=1), config, False)
    assert state_path.exists()
    report = train_from_demos(replace(request, resume=True), replace(config, progress=False), False)
    assert report["resumed_from_step"] == 10 and not state_path.exists()
    a, meta_a = load_checkpoint(tmp_path / "ref.pt")
    b, meta_b = load_checkpoint(out)
    assert _same_weights(a.state_dict(), b.state_dict())
    assert meta_a["best_step"] == meta_b["best_step"]
    np.testing.assert_equal(report["history"], ref["history"])
    with pytest.raises(TrainStateError, match="no training state .* to resume"):
        train_from_demos(replace(request, resume=True), config, False)


def test_hsim_train_interrupted_before_the_first_state_says_nothing_is_kept(tmp_path, fake_demos, monkeypatch) -> None:
    import perception.learning.task_training as tt
    from hsim.demos.train import TrainInterrupted, TrainRequest, train_from_demos

    def interrupted(*a, **kw):
        raise KeyboardInterrupt

    monkeypatch.setattr(tt, "train_on_task", interrupted)
    with pytest.raises(TrainInterrupted, match="before the first training state .*every 5 steps.*nothing to resume"):
        train_from_demos(TrainRequest(NUT_SCENE, demos=fake_demos, out=tmp_path / "m.pt"), CONFIG, False)


def _cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "hsim", "train", str(NUT_SCENE), *args], capture_output=True,
                          text=True, cwd=REPO)


def test_cli_resume_refusals_are_one_line(tmp_path, capsys) -> None:
    """The first refusal from a real ``python -m hsim train``, the others through the CLI's ``main`` here (a
    process each would add a torch import each, ~3 s, to the suite)."""
    from hsim.cli import main

    out = tmp_path / "m.pt"
    proc = _cli("--demos", str(tmp_path), "--out", str(out), "--resume")
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "no training state" in lines[0] and "m.train-state.pt" in lines[0], proc.stderr
    (tmp_path / "m.train-state.pt").write_bytes(b"garbage")
    code = main(["train", str(NUT_SCENE), "--demos", str(tmp_path), "--out", str(out)])
    lines = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(lines) == 1 and "--resume" in lines[0] and "delete it" in lines[0], lines
    code = main(["train", str(NUT_SCENE), "--demos", str(tmp_path), "--out", str(out), "--resume"])
    lines = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(lines) == 1 and "not a torch checkpoint" in lines[0], lines


def test_hsim_train_stopped_by_sigterm_says_so_and_keeps_its_state(tmp_path, fake_demos, monkeypatch, capsys) -> None:
    """SIGTERM (a scheduler's stop) ends a training as Ctrl-C does: one line naming it, the state kept, exit 130."""
    import os
    import signal

    import perception.learning.train_state as state_mod
    from hsim.cli import main

    real_save = state_mod.save_train_state

    def save_then_term(path, state):
        real_save(path, state)
        if state.step == 10:
            os.kill(os.getpid(), signal.SIGTERM)

    monkeypatch.setattr(state_mod, "save_train_state", save_then_term)
    out = tmp_path / "m.pt"
    before = signal.getsignal(signal.SIGTERM)
    code = main(["train", str(NUT_SCENE), "--demos", str(fake_demos), "--out", str(out), "--view", "camera",
                 "--channels", "rgb", "--width", "0.125", "--steps", "20", "--eval-every", "5", "--batch-size", "4",
                 "--lr", "3e-3", "--max-shift-px", "2", "--no-gripper-input", "--threads", "1", "--json"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 130
    assert len(err) == 1 and "state of step 10 of 20 is kept" in err[0] and "(SIGTERM)" in err[0], err
    assert (tmp_path / "m.train-state.pt").exists() and not out.exists()
    assert signal.getsignal(signal.SIGTERM) == before  # the handlers are put back


def test_patience_stops_a_training_that_no_longer_improves_and_keeps_its_best_weights() -> None:
    """A learning rate too small to change the score: the first validation stays best, the next one stops it."""
    train, val = _frames(12, 0), _frames(6, 1)
    config = replace(CONFIG, lr=1e-12, patience=1)
    states: list[TrainState] = []
    result = train_on_task(train, val, SUBTASKS, config, on_state=states.append)
    assert result.stopped_at_step == 10 and [h["step"] for h in result.history] == [5, 10]
    assert result.best_step == 5
    assert [s.step for s in states] == [5]  # no state is written for the step that stopped it
    assert _same_weights(result.model.state_dict(), states[0].best_weights)
    full = train_on_task(train, val, SUBTASKS, replace(config, patience=0))
    assert full.stopped_at_step == 0 and full.history[-1]["step"] == config.steps


def test_periodic_validation_on_every_nth_frame_then_the_kept_weights_on_all() -> None:
    train, val = _frames(12, 0), _frames(7, 1)
    result = train_on_task(train, val, SUBTASKS, replace(CONFIG, val_stride=3))
    assert all(h["frames"] == 3 for h in result.history)  # frames 0, 3 and 6
    assert result.best is not None and result.best.frames == len(val)


@pytest.mark.parametrize("field,value", [("patience", -1), ("val_stride", 0)])
def test_schedule_settings_out_of_range_are_refused(field, value) -> None:
    with pytest.raises(ValueError, match=field):
        replace(CONFIG, **{field: value})


def test_schedule_flags_and_the_training_benchmarks_refuse_bad_input_in_one_line(tmp_path, capsys) -> None:
    from hsim.cli import main

    for flags, expect in ((["--patience", "-1"], "patience must be >= 0"),
                          (["--val-stride", "0"], "val_stride must be >= 1")):
        assert main(["train", str(NUT_SCENE), "--demos", str(tmp_path), *flags]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and expect in err[0], err
    for script, argv, expect in (("train_profile.py", ["--scene", str(tmp_path / "no.xml")], "no scene at"),
                                 ("train_speed.py", ["--demos", str(tmp_path / "nope")], "no demonstration folder")):
        proc = subprocess.run([sys.executable, str(REPO / "benchmarks" / script), *argv], capture_output=True,
                              text=True, timeout=120)
        lines = proc.stderr.strip().splitlines()
        assert proc.returncode == 2 and len(lines) == 1 and expect in lines[0], proc.stderr
