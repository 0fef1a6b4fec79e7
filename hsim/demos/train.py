"""``hsim train``: SEA Net (or the Transporter baseline) from self-labelled demonstrations, checkpoint with its provenance."""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from hsim.version import __version__
from hsim.errors import HsimError, TrainStateError
from hsim.outputs import check_output_file, write_error
from hsim.demos.labelling import DEFAULT_WINDOW_S, demo_files, label_demo, label_report
from hsim.scene import load
from hsim.policies.checkpoints import task_meta
from hsim.actions import transporter_roles
from perception.networks.models import model_spec

VAL_FRACTION = 0.2


@dataclass(frozen=True)
class TrainRequest:
    """What to train on, how the demonstrations become training images, and where the checkpoint goes.

    Attributes:
        scene: scene MJCF file, e.g. scenes/nut_assembly.xml.
        demos: folder written by hsim collect.
        out: checkpoint to write (default runs/seanet.pt, or runs/transporter.pt with --model transporter).
        max_demos: use only the first N successful demonstrations.
        frame_stride: train on every n-th frame of each demonstration (validation uses all).
        appearances: training images per frame: the frame re-rendered from its logged state with the
            scene's own appearance, then under appearances - 1 scene randomisations drawn from the task's
            "randomization" block (light, surfaces, a moved camera, clutter); 1 = the scene as it was.
        val_fraction: demonstrations held out for validation, from 20 demonstrations on (fewer all train,
            and the weights after the last step are kept).
        turn_objects: the drawn training images also turn every object that rests away from the hand
            about its own vertical axis (yaws the demonstrations never showed; see hsim.demos.rerender).
            On by default: from 5 and 10 demonstrations it is what lifts closed-loop success to the
            bar (docs/results/data_efficiency.md).
        workers: render processes (default: one per CPU).
        window_s: gripper actuations shorter than this are noise when segmenting (Algorithm 2's window).
        resume: continue the interrupted training whose state lies beside --out (OUT with the suffix
            .train-state.pt, written every --eval-every steps) to the same end; it must have had the same
            flags, demonstrations and scene. Without --resume such a state is refused, not overwritten.
    """

    scene: Path = field(metadata={"positional": True})
    demos: Path = Path("runs/demos")
    out: Path | None = None
    max_demos: int | None = None
    frame_stride: int = 2
    appearances: int = 4
    val_fraction: float = 0.2
    turn_objects: bool = field(default=True, metadata={"flag": "--no-turn-objects"})
    workers: int | None = None
    window_s: float = field(default=DEFAULT_WINDOW_S, metadata={"cli": False})
    resume: bool = False

    def __post_init__(self) -> None:
        if self.frame_stride < 1:
            raise HsimError(f"frame stride must be >= 1, got {self.frame_stride}")
        if self.max_demos is not None and self.max_demos < 1:
            raise HsimError(f"max demos must be >= 1, got {self.max_demos}")
        if self.appearances < 1:
            raise HsimError(f"appearances must be >= 1, got {self.appearances}")
        if not 0.0 <= self.val_fraction < 1.0:
            raise HsimError(f"val fraction must be in [0, 1), got {self.val_fraction}")
        if self.workers is not None and self.workers < 1:
            raise HsimError(f"workers must be >= 1, got {self.workers}")

    def out_path(self, model: str) -> Path:
        return self.out if self.out is not None else Path(f"runs/{model.replace('_', '')}.pt")


MIN_DEMOS_FOR_VALIDATION = 20


def view_for(task: Any, config: Any) -> Any:
    """The perception view a training config asks for, with the task's heightmap grid."""
    from perception.geometry.views import ViewError, ViewSpec

    try:
        return ViewSpec(kind=config.view, channels=tuple(config.channels), heightmap=task.camera.heightmap)
    except ViewError as exc:
        raise HsimError(f"{task.source}: {exc}") from None


# -- rendering the demonstrations' frames (one process per CPU) ---------------------------

_RENDER: dict[str, Any] = {}


def _render_init(scene_path: str, want_rgb: bool) -> None:
    import os

    os.environ.setdefault("OMP_NUM_THREADS", "1")
    from hsim.demos.rerender import FrameRenderer
    from hsim.world.randomize import load_task_randomization
    from hsim.world.task import task_path_for

    randomization = load_task_randomization(task_path_for(Path(scene_path)))
    scene = load(Path(scene_path), randomization=randomization)
    _RENDER["renderer"] = FrameRenderer(scene, rgb=want_rgb)


def _render_job(job: tuple[str, float, Any, str, int, int, bool, bool]) -> tuple[str, Any, Any]:
    """(role, labelled demo's report, dataset) for one demonstration file."""
    from hsim.demos.rerender import demo_views

    path, window_s, view, role, stride, appearances, original, turn = job
    renderer = _RENDER["renderer"]
    demo = label_demo(path, renderer.scene.task, window_s)
    frames = np.arange(0, len(demo.labels), stride)
    data = demo_views(demo, renderer, view, frames, appearances, original, turn) if demo.success else None
    slim = replace(demo, images_rgb=demo.images_rgb[:0], states=())
    return role, slim, data


def render_training_sets(scene_path: Path, files: list[Path], n_val: int, request: TrainRequest, view: Any,
                         progress: bool) -> tuple[list[Any], Any, dict[str, Any]]:
    """Label and re-render the demonstrations: (labelled demos, training set, validation sets by name).

    Training: every ``frame_stride``-th frame under ``appearances`` appearances (the first the scene's
    own). Validation (the last ``n_val`` demonstrations, every frame): "default" (the scene's own
    appearance) and "randomized" (one drawn appearance per frame), reported apart.
    """
    import multiprocessing as mp
    import os

    from perception.data.keypoint_data import KeypointDataset

    train_files, val_files = files[:len(files) - n_val], files[len(files) - n_val:]
    jobs = [(str(f), request.window_s, view, "train", request.frame_stride, request.appearances, True,
             request.turn_objects) for f in train_files]
    for f in val_files:
        jobs += [(str(f), request.window_s, view, "default", 1, 1, True, False),
                 (str(f), request.window_s, view, "randomized", 1, 1, False, False)]
    workers = max(1, min(request.workers or os.cpu_count() or 1, len(jobs)))
    want_rgb = "rgb" in view.channels
    results: list[tuple[str, Any, Any]] = []
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(jobs), desc="label and re-render demonstrations", unit="demo", leave=False)
    if workers == 1:
        _render_init(str(scene_path), want_rgb)
        try:
            for job in jobs:
                results.append(_render_job(job))
                if bar is not None:
                    bar.update(1)
        finally:
            _RENDER.pop("renderer").close()
    else:
        with mp.get_context("spawn").Pool(workers, initializer=_render_init, initargs=(str(scene_path), want_rgb)) as pool:
            for r in pool.imap(_render_job, jobs):
                results.append(r)
                if bar is not None:
                    bar.update(1)
    if bar is not None:
        bar.close()
    demos = [d for role, d, _ in results if role in ("train", "default")]
    by_role: dict[str, list[Any]] = {}
    for role, _d, data in results:
        if data is not None:
            by_role.setdefault(role, []).append(data)
    if "train" not in by_role:
        raise HsimError(f"{request.demos}: no successful demonstration to train on")
    train = KeypointDataset.concatenate(by_role.pop("train"))
    vals = {name: KeypointDataset.concatenate(parts) for name, parts in by_role.items()}
    return demos, train, vals


class TrainInterrupted(KeyboardInterrupt):
    """``hsim train`` stopped by Ctrl-C; the message says what was kept and how to go on."""


def _prepare_state(request: TrainRequest, state_path: Path) -> Any:
    """The state to resume (``--resume``), or None for a fresh training; refusals in one line, before any work."""
    from hsim.demos.train_state import read_train_state

    if request.resume:
        if not state_path.exists():
            raise TrainStateError(f"no training state {state_path} to resume (an interrupted hsim train leaves one "
                                  f"every --eval-every steps; a finished one removes it): drop --resume")
        return read_train_state(state_path)
    if state_path.exists():
        raise TrainStateError(f"{state_path} holds an unfinished training's state: continue it with --resume (the "
                              f"same command), or delete it to start again")
    return None


def _interrupted(kept_step: int, config: Any, state_path: Path) -> TrainInterrupted:
    """The Ctrl-C message; the step is read back from the state file (a stop can fall between its save and the
    bookkeeping), else the last one saved."""
    if state_path.exists():
        from perception.learning.train_state import load_train_state

        try:
            kept_step = load_train_state(state_path).step
        except (ValueError, OSError):
            pass
    if kept_step:
        return TrainInterrupted(f"interrupted; the training state of step {kept_step} of {config.steps} is kept in "
                                f"{state_path}: run the same command with --resume to go on")
    return TrainInterrupted(f"interrupted before the first training state (one is written every {config.eval_every} "
                            f"steps): nothing to resume")


@dataclass
class _TrainingInputs:
    """A task's demonstrations, checked and rendered for one training: what it reads and the checkpoint records.

    Attributes:
        task / view: the scene's task and the perception view the images are in.
        files: the successful demonstration files used; n_val: how many of them (the last) are held out.
        demos: the labelled demonstrations (the training ones and the held-out ones, without images).
        train_set / val_sets: the rendered training frames and the validation sets by name.
        fingerprint: what the training is made from (checked against a resumed state's).
        labelling_s: wall seconds from the start to the end of the labelling and re-rendering.
        subtask_keypoints: the keypoint indices each sub-task uses; subtask_roles: their role channels
            (the Transporter baseline's; None for SEA Net).
    """

    task: Any
    view: Any
    files: list[Path]
    n_val: int
    demos: list[Any]
    train_set: Any
    val_sets: dict[str, Any]
    fingerprint: dict[str, Any]
    labelling_s: float
    subtask_keypoints: list[list[int]]
    subtask_roles: list[list[int]] | None


def _check_class_head_fits(task: Any, config: Any) -> None:
    """Refuse (before any rendering) a class head that the task has too few keypoints for."""
    classes = len(task.subtasks) + 1
    if model_spec(config.model).class_head and len(task.keypoints) < classes:
        raise HsimError(f"{task.source}: SEA Net's class head reads one logit per keypoint channel, and the "
                        f"task has {len(task.keypoints)} keypoints for {classes} classes (its sub-tasks and "
                        "done): give it at least as many keypoints")


def _successful_demos(request: TrainRequest) -> list[Path]:
    """The demonstration files to train on: the successful ones, the first ``max_demos`` of them."""
    files = demo_files(request.demos)
    ok = [f for f in files if _succeeded(f)]
    if request.max_demos is not None:
        ok = ok[:request.max_demos]
    if not ok:
        raise HsimError(f"{request.demos}: no successful demonstration to train on (record some with "
                        f"`hsim collect`)")
    return ok


def _subtask_targets(task: Any, config: Any) -> tuple[list[list[int]], list[list[int]] | None]:
    """(the keypoint indices each sub-task uses, their role channels or None for a model with a class head)."""
    subtask_keypoints = [[task.keypoint_index(k) for k in st.keypoints] for st in task.subtasks]
    subtask_roles = None
    if not model_spec(config.model).class_head:
        try:
            subtask_roles = [list(transporter_roles(st)) for st in task.subtasks]
        except ValueError as exc:
            raise HsimError(str(exc)) from None
    return subtask_keypoints, subtask_roles


def _training_inputs(request: TrainRequest, config: Any, state: Any, state_path: Path, progress: bool,
                     t0: float) -> _TrainingInputs:
    """Load the scene, pick, label and re-render the demonstrations, holding some out (from 20 on).

    A resumed ``state`` is checked against the inputs' fingerprint before the rendering (the settings and
    files) and after it (the images); ``t0`` is the training's start, for ``labelling_s``.
    """
    from hsim.demos.train_state import check_fingerprint, image_fingerprint, input_fingerprint

    scene = load(request.scene)
    task = scene.task
    _check_class_head_fits(task, config)
    view = view_for(task, config)
    ok = _successful_demos(request)
    fingerprint = input_fingerprint(request, config, ok)
    if state is not None:
        check_fingerprint(state_path, state.fingerprint, fingerprint)
    n_val = int(round(request.val_fraction * len(ok))) if len(ok) >= MIN_DEMOS_FOR_VALIDATION else 0
    demos, train_set, val_sets = render_training_sets(request.scene, ok, n_val, request, view, progress)
    fingerprint["images"] = image_fingerprint(train_set, val_sets)
    if state is not None:
        check_fingerprint(state_path, state.fingerprint, fingerprint)
    labelling_s = time.perf_counter() - t0
    subtask_keypoints, subtask_roles = _subtask_targets(task, config)
    return _TrainingInputs(task=task, view=view, files=ok, n_val=n_val, demos=demos, train_set=train_set,
                           val_sets=val_sets, fingerprint=fingerprint, labelling_s=labelling_s,
                           subtask_keypoints=subtask_keypoints, subtask_roles=subtask_roles)


@dataclass
class _StateKeeper:
    """The training's ``on_state``: writes each periodic state beside the checkpoint, with the inputs' fingerprint.

    ``kept_step`` is the step of the last state written (a resumed one's at first; 0: none); a write that
    fails raises the output error, saying which state stays and how to go on.
    """

    state_path: Path
    save: Callable[[Path, Any], None]
    kept_step: int = 0
    fingerprint: dict[str, Any] = field(default_factory=dict)

    def __call__(self, s: Any) -> None:
        s.fingerprint = dict(self.fingerprint)
        try:
            self.save(self.state_path, s)
        except OSError as exc:
            err = write_error(self.state_path, exc, "training state")
            kept = f"the state of step {self.kept_step} stays" if self.kept_step else "no earlier state was kept"
            raise type(err)(f"{err}; {kept}: free space, then run the same command"
                            f"{' with --resume' if self.kept_step else ''}") from None
        self.kept_step = s.step


def _checkpoint_meta(request: TrainRequest, config: Any, inputs: _TrainingInputs, result: Any) -> dict[str, Any]:
    """The checkpoint's provenance: the task, the data and its split, the settings, the kept weights' metrics."""
    train_set, val_sets = inputs.train_set, inputs.val_sets
    return {
        **task_meta(inputs.task),
        "scene": str(request.scene),
        "hsim_version": __version__,
        "view": inputs.view.as_dict(),
        "train_seeds": sorted({int(g) for g in train_set.groups}),
        "val_seeds": sorted({int(g) for v in val_sets.values() for g in v.groups}),
        "train_frames": len(train_set),
        "frame_stride": request.frame_stride,
        "appearances": request.appearances,
        "turn_objects": request.turn_objects,
        "val_frames": {name: len(v) for name, v in val_sets.items()},
        "train_config": asdict(config),
        "val_metrics": result.best.as_dict() if result.best else None,
        "val_metrics_by_set": {name: m.as_dict() for name, m in result.best_by_set.items()},
        "best_step": result.best_step,
        "labelling": label_report(inputs.demos),
    }


def _save_checkpoint(out_path: Path, model: Any, meta: dict[str, Any], kept_step: int, state_path: Path) -> None:
    """Write the checkpoint; a failed write removes its partial file and says the training state stays."""
    from perception.learning.training import save_checkpoint

    try:
        save_checkpoint(out_path, model, meta)
    except OSError as exc:
        out_path.with_suffix(out_path.suffix + ".tmp").unlink(missing_ok=True)
        err = write_error(out_path, exc, "checkpoint")
        raise type(err)(f"{err}; the training state of step {kept_step} stays in {state_path}: free space, then "
                        f"run the same command with --resume") from None


def _train_report(out_path: Path, inputs: _TrainingInputs, meta: dict[str, Any], result: Any,
                  t0: float) -> dict[str, Any]:
    """``hsim train``'s report of a written checkpoint (see :func:`train_from_demos`); ``t0``: the start."""
    return {
        "checkpoint": str(out_path),
        "checkpoint_mb": round(out_path.stat().st_size / 1e6, 2),
        "view": inputs.view.as_dict(),
        "demonstrations": len(inputs.files),
        "train_demos": len(meta["train_seeds"]),
        "val_demos": inputs.n_val,
        "train_frames": len(inputs.train_set),
        "labelling": meta["labelling"],
        "history": result.history,
        "best_step": result.best_step,
        "resumed_from_step": result.resumed_from_step,
        "stopped_at_step": result.stopped_at_step,
        "val_metrics": meta["val_metrics"],
        "val_metrics_by_set": meta["val_metrics_by_set"],
        "labelling_s": round(inputs.labelling_s, 1),
        "training_s": round(result.wall_s, 1),
        "total_s": round(time.perf_counter() - t0, 1),
    }


def train_from_demos(request: TrainRequest, config: Any = None, progress: bool = True) -> dict[str, Any]:
    """Label and re-render the demonstrations, hold some out (from 20 on), train, write the checkpoint.

    Every ``eval_every`` steps the training's state is written beside the checkpoint
    (:mod:`hsim.demos.train_state`); ``request.resume`` goes on from it (refused, before any work where
    it can be, when it was made by other settings, demonstrations or scene); it is removed once the
    checkpoint is written. Ctrl-C raises :class:`TrainInterrupted`, whose message says what was kept.

    Returns a report: label agreement, frame counts, validation metrics per
    evaluation and of the kept model (the scene's own appearance and drawn ones apart), wall times.
    """
    from hsim.demos.train_state import train_state_path
    from perception.learning.task_training import TaskTrainConfig, train_on_task
    from perception.learning.train_state import save_train_state

    config = config or TaskTrainConfig(progress=progress)
    out_path = request.out_path(config.model)
    check_output_file(out_path, what="checkpoint")  # before any work
    state_path = train_state_path(out_path)
    state = _prepare_state(request, state_path)
    keeper = _StateKeeper(state_path, save_train_state, kept_step=0 if state is None else state.step)
    t0 = time.perf_counter()
    try:
        inputs = _training_inputs(request, config, state, state_path, progress, t0)
        keeper.fingerprint = inputs.fingerprint
        try:
            result = train_on_task(inputs.train_set, inputs.val_sets, inputs.subtask_keypoints, config,
                                   inputs.subtask_roles, view=inputs.view, resume=state, on_state=keeper)
        except ValueError as exc:
            if state is None:
                raise
            raise TrainStateError(f"cannot resume from {state_path}: {exc}; delete it to start again") from None
    except KeyboardInterrupt:
        raise _interrupted(keeper.kept_step, config, state_path) from None
    meta = _checkpoint_meta(request, config, inputs, result)
    _save_checkpoint(out_path, result.model, meta, keeper.kept_step, state_path)
    report = _train_report(out_path, inputs, meta, result, t0)
    report_path = out_path.with_suffix(".report.json")
    report_path.write_text(json.dumps(report, indent=2, default=float))
    state_path.unlink(missing_ok=True)  # the checkpoint is written: nothing left to resume
    return report


def _succeeded(path: Path) -> bool:
    """Whether a demonstration file's outcome says it succeeded (read without decoding its images)."""
    from hsim.log.messages import TOPIC_EPISODE
    from hsim.log.reader import read_episode

    log = read_episode(path, topics=[TOPIC_EPISODE], decode_images=False)
    return bool(log.outcome and log.outcome.success)


def format_train_report(report: dict[str, Any]) -> str:
    m = report["val_metrics"] or {}
    lab = report["labelling"]
    heads = ", ".join(f"{100 * h:.0f}%" for h in m.get("per_head_strict", []))
    cls = m.get("classification", np.nan)
    cls_text = "no class head (the task's order picks the sub-task)" if cls is None or np.isnan(cls) \
        else f"classification {100 * cls:.1f}%"
    return "\n".join([
        f"wrote {report['checkpoint']} ({report['checkpoint_mb']} MB), weights of step {report['best_step']}"
        + (f" (resumed from step {report['resumed_from_step']})" if report.get("resumed_from_step") else ""),
        f"demonstrations: {report['train_demos']} train, {report['val_demos']} validation; "
        f"{lab['frames']} frames, {report['train_frames']} training images; segmentation agrees with the expert "
        f"on {100 * lab['segmentation_agreement']:.2f}% of frames",
        *(f"validation ({name}): overall {100 * v['overall_strict']:.1f}% at 2 px, "
          f"{100 * v['overall_lenient']:.1f}% at 20 px, classification {100 * v['classification']:.1f}%"
          for name, v in report["val_metrics_by_set"].items()),
        *([f"per head at 2 px ({next(iter(report['val_metrics_by_set']), '')}): {heads}; {cls_text}"] if m else
          ["no held-out validation (fewer than 20 demonstrations): the weights after the last step are kept"]),
        f"time: labelling and re-rendering {report['labelling_s']} s, training {report['training_s']} s",
    ])
