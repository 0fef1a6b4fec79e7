"""Loading the Transporter baseline's checkpoints for a task (the checks are :mod:`hsim.seanet_policy`'s)."""

from __future__ import annotations

from pathlib import Path

from hsim.errors import CheckpointError
from hsim.seanet_policy import load_for_task
from hsim.task import Task


class TransporterPolicy:
    """Factory for :class:`perception.transporter_policy.TransporterPolicy` from a checkpoint."""

    @staticmethod
    def check_checkpoint(path: Path | None, task: Task) -> Path:
        _model, _meta, path = load_for_task(path, task, kind="transporter")
        return path

    @staticmethod
    def from_checkpoint(path: Path | None, task: Task, num_threads: int | None = None):  # noqa: ANN205
        import os

        from perception.baselines import transporter_roles
        from perception.sea_net_policy import PolicyConfig
        from perception.transporter_policy import SubtaskStep
        from perception.transporter_policy import TransporterPolicy as Policy

        model, _meta, path = load_for_task(path, task, kind="transporter")
        threads = num_threads or min(2, os.cpu_count() or 1)
        try:
            steps = [SubtaskStep(st.name, st.primitive, st.object, tuple(task.keypoint_index(k) for k in st.keypoints),
                                 transporter_roles(st.primitive, len(st.keypoints))) for st in task.subtasks]
            return Policy(model, steps, len(task.keypoint_names), (task.camera.height, task.camera.width),
                          PolicyConfig(num_threads=threads), checkpoint_path=str(path))
        except ValueError as exc:
            raise CheckpointError(f"{path}: {exc}") from None
