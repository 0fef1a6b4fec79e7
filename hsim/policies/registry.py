"""The perception policies, found by name: the one table of them, and how each is loaded.

======================  ==========================================================
name                    what it is
======================  ==========================================================
``seanet``              SEA Net from a checkpoint (default: the one beside the scene)
``oracle``              ground-truth keypoints through the same camera (no checkpoint)
``transporter``         the Transporter pick-net baseline; follows the task's order
======================  ==========================================================

:func:`load_policy` resolves a name and a checkpoint for a task and loads the
checkpoint once; :meth:`LoadedPolicy.for_episode` then hands each episode its
policy (the learned ones are shared by every episode of the process; the
oracle is bound to each episode's state).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Protocol

import mujoco

from hsim.errors import CheckpointError, InvalidConfig
from hsim.policies.checkpoints import default_checkpoint, load_for_task
from hsim.scene import Scene
from hsim.world.task import Task
from perception.geometry.camera import CameraModel
from perception.policies.policy import KeypointGeometry, PerceptionPolicy


class EpisodeView(Protocol):
    """What a policy bound to an episode may hold on to (the oracle reads its state)."""

    scene: Scene
    data: mujoco.MjData
    camera: CameraModel


#: builds a learned policy: (model, meta, checkpoint path, task, inference settings) -> policy
LearnedBuilder = Callable[[Any, dict[str, Any], Path, Task, Any], PerceptionPolicy]


@dataclass(frozen=True)
class PolicyEntry:
    """One row of the table.

    Attributes:
        name: the ``--perception`` name.
        summary: one line for ``--help``.
        model_kind: the model kind its checkpoint holds; None when it needs no checkpoint.
        ships_default: a default checkpoint lies beside each scene (``scenes/<task>.seanet.pt``).
        follows_task_order: its sub-task comes from the task's order and the robot's record.
        build_learned: for a learned policy, builds it from the loaded checkpoint.
        build_for_episode: for a policy bound to an episode's state, builds it per episode.
        reference: the perception the tools' tables and plots set beside a learned one (ground truth seen
            through the same camera: what is left is the controller's error).
    """

    name: str
    summary: str
    model_kind: str | None = None
    ships_default: bool = False
    follows_task_order: bool = False
    build_learned: LearnedBuilder | None = None
    build_for_episode: Callable[[EpisodeView], PerceptionPolicy] | None = None
    reference: bool = False


def _view(model: Any, meta: dict[str, Any], path: Path) -> Any:
    """The view a checkpoint's network was trained on (none recorded: the camera's RGB, as before views)."""
    from perception.geometry.views import ViewError, ViewSpec

    try:
        view = ViewSpec.from_dict(meta.get("view"))
    except (ViewError, KeyError, TypeError, ValueError) as exc:
        raise CheckpointError(f"{path}: its view is unreadable ({exc})") from None
    if view.num_channels != model.config.in_channels:
        raise CheckpointError(f"{path}: its view has {view.num_channels} channels but the network takes "
                              f"{model.config.in_channels}")
    return view


def _seanet(model: Any, meta: dict[str, Any], path: Path, task: Task, settings: Any) -> PerceptionPolicy:
    from perception.policies.sea_net_policy import SeaNetPolicy

    subtask_keypoints = [[task.keypoint_index(k) for k in st.keypoints] for st in task.subtasks]
    view = _view(model, meta, path)
    return SeaNetPolicy(model, list(task.subtask_names), subtask_keypoints, (task.camera.height, task.camera.width),
                        settings, checkpoint_path=str(path), view=view,
                        geometry=KeypointGeometry(task.keypoint_plane_z_m, task.rigid_pairs, task.apart_pairs,
                                                  task.fixture_tops))


def _transporter(model: Any, meta: dict[str, Any], path: Path, task: Task, settings: Any) -> PerceptionPolicy:
    from hsim.actions.order import next_subtask, record_states
    from hsim.actions import transporter_roles
    from perception.policies.transporter_policy import SubtaskStep, TransporterPolicy

    def next_step(held: str | None, placed: tuple[str, ...]) -> int | None:
        return next_subtask(task, record_states(task, held, placed))

    try:
        steps = [SubtaskStep(st.name, tuple(task.keypoint_index(k) for k in st.keypoints),
                             transporter_roles(st)) for st in task.subtasks]
        return TransporterPolicy(model, steps, next_step, KeypointGeometry(task.keypoint_plane_z_m),
                                 (task.camera.height, task.camera.width), settings,
                                 checkpoint_path=str(path), view=_view(model, meta, path))
    except ValueError as exc:
        raise CheckpointError(f"{path}: {exc}") from None


def _oracle(episode: EpisodeView) -> PerceptionPolicy:
    from hsim.policies.oracle import OraclePolicy

    return OraclePolicy(episode.scene, episode.data, episode.camera)


POLICIES: dict[str, PolicyEntry] = {e.name: e for e in (
    PolicyEntry("seanet", "SEA Net, the learned policy (default checkpoint: the one shipped beside the scene)",
                model_kind="sea_net", ships_default=True, build_learned=_seanet),
    PolicyEntry("oracle", "ground-truth keypoints projected through the same camera, for separating perception "
                          "errors from control errors", build_for_episode=_oracle, reference=True),
    PolicyEntry("transporter", "the Transporter pick-net baseline: no class head, follows the task's order "
                               "(needs --checkpoint from `hsim train --model transporter`)",
                model_kind="transporter", follows_task_order=True, build_learned=_transporter),
)}

#: the perception the tools set beside a learned one (the oracle)
REFERENCE_PERCEPTION: str = next(e.name for e in POLICIES.values() if e.reference)
#: the perceptions whose decisions are learned (a checkpoint's)
LEARNED_PERCEPTIONS: tuple[str, ...] = tuple(e.name for e in POLICIES.values() if e.model_kind)

#: model kind -> the perception that runs it
PERCEPTION_OF_KIND: dict[str, str] = {e.model_kind: e.name for e in POLICIES.values() if e.model_kind}


def policy_entry(name: str) -> PolicyEntry:
    """The table row of ``name``; InvalidConfig naming the choices otherwise."""
    if name not in POLICIES:
        raise InvalidConfig(f"perception must be one of {sorted(POLICIES)}, got {name!r}")
    return POLICIES[name]


def checkpoint_for(name: str, checkpoint: Path | None, task: Task) -> Path | None:
    """The checkpoint a perception will load: the given one, the shipped default, or None (needs none)."""
    entry = policy_entry(name)
    if entry.model_kind is None:
        return None
    if checkpoint is not None:
        return Path(checkpoint)
    if not entry.ships_default:
        raise CheckpointError(f"--perception {name} needs --checkpoint (train one with "
                              f"`hsim train SCENE --model {entry.model_kind}`); only SEA Net ships a default")
    return default_checkpoint(task)


@dataclass(frozen=True)
class LoadedPolicy:
    """A perception ready for a run's episodes (its checkpoint, if any, loaded once).

    Attributes:
        entry: the table row.
        checkpoint: the checkpoint file used, or None.
    """

    entry: PolicyEntry
    checkpoint: Path | None
    _shared: PerceptionPolicy | None = None

    @property
    def name(self) -> str:
        return self.entry.name

    def for_episode(self, episode: EpisodeView) -> PerceptionPolicy:
        """The policy deciding ``episode``'s frames."""
        if self._shared is not None:
            return self._shared
        assert self.entry.build_for_episode is not None
        return self.entry.build_for_episode(episode)


#: torch threads a learned policy infers with, pinned: convolutions summed over another thread split round
#: differently, and a pixel that moves changes an episode. One per process also keeps workers off each other.
INFERENCE_THREADS = 1


def load_policy(name: str, checkpoint: Path | None, task: Task, num_threads: int | None = None,
                rigid_pairs: bool = True, device: str = "cpu") -> LoadedPolicy:
    """Resolve and load a perception for ``task``.

    Args:
        name: a name of :data:`POLICIES`.
        checkpoint: its checkpoint (None: the shipped default where there is one).
        num_threads: torch threads for inference (default: :data:`INFERENCE_THREADS`, whatever the number
            of workers, so that a decision's numerics never depend on them).
        rigid_pairs: read a rigid body's two keypoints as a pair (see
            :class:`perception.policies.sea_net_policy.PolicyConfig`); False: each channel's own peak.
        device: where a learned policy's network runs (auto, cpu, cuda).
    Raises:
        InvalidConfig: unknown name. CheckpointError: missing, unreadable, of another kind or for
        another task.
    """
    entry = policy_entry(name)
    path = checkpoint_for(name, checkpoint, task)
    if entry.build_learned is not None and path is not None:
        from perception.learning.device import resolve_device

        try:
            resolve_device(device)
        except ValueError as exc:
            raise InvalidConfig(str(exc)) from None
    if entry.build_learned is None or path is None:
        return LoadedPolicy(entry, None)
    model, meta = load_for_task(path, task, entry.model_kind, PERCEPTION_OF_KIND)
    from perception.policies.sea_net_policy import PolicyConfig

    settings = PolicyConfig(num_threads=num_threads or INFERENCE_THREADS, device=device)
    if not rigid_pairs:
        settings = replace(settings, rigid_tolerance_m=None)
    return LoadedPolicy(entry, path, entry.build_learned(model, meta, path, task, settings))
