"""The one table of perception models: what each network is, where its classes live, what it can be used for.

A row names the network and its config class by import path (this module imports no torch, so the command
line builds its flags from it), and declares what the rest of the code asks of a model: whether it reads out
heatmaps, whether it has a class head (without one it follows the task's order through role channels),
whether ``hsim train`` trains it on a task's demonstrations, and its name in the thesis's studies. Nothing
outside this table compares a model's name; a new model is its network module, a row here and, to run it
in the loop, a row of ``hsim.policies.registry.POLICIES``.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True)
class ModelSpec:
    """One perception model.

    Attributes:
        kind: its checkpoint kind (the network class's ``kind``).
        title: its name in the studies' reports.
        network: ``module:Class`` of the ``nn.Module``.
        config: ``module:Class`` of its config dataclass.
        heatmap: it reads keypoints out of per-channel heatmaps (target sigma, sub-pixel read-out and pooling
            apply; the studies' integer-argmax column and paired test are made for it).
        class_head: it predicts the sub-task. Without one it follows the task's order, each keypoint of a
            sub-task a role channel (``hsim.actions``' ``transporter_roles``), and a study runs it only on the
            dataset where the target is given by the order of the sub-tasks.
        trains_on_task: ``hsim train --model`` trains it on demonstrations.
        sequential_study: the thesis's sequential study (one sub-task after another) trains it.
    """

    kind: str
    title: str
    network: str
    config: str
    heatmap: bool
    class_head: bool
    trains_on_task: bool
    sequential_study: bool = False

    def classes(self) -> tuple[type, type]:
        """(network class, config class), imported on demand (torch)."""
        return _load(self.network), _load(self.config)


def _load(path: str) -> Any:
    module, name = path.split(":")
    return getattr(importlib.import_module(module), name)


MODELS: dict[str, ModelSpec] = {m.kind: m for m in (
    ModelSpec("sea_net", "SEA Net", "perception.networks.sea_net:SeaNet", "perception.networks.sea_net:SeaNetConfig",
              heatmap=True, class_head=True, trains_on_task=True, sequential_study=True),
    ModelSpec("transporter", "Transporter pick net", "perception.networks.baselines:TransporterPickNet",
              "perception.networks.baselines:TransporterConfig", heatmap=True, class_head=False, trains_on_task=True),
    ModelSpec("regression", "Regression Model", "perception.networks.baselines:RegressionNet",
              "perception.networks.baselines:RegressionConfig", heatmap=False, class_head=True, trains_on_task=False),
    ModelSpec("yolo", "Modified YOLO Network", "perception.networks.baselines:YoloDetector", "perception.networks.baselines:YoloConfig",
              heatmap=False, class_head=True, trains_on_task=False),
)}

#: The thesis's own model: the studies' ablation variants change its recipe.
THESIS_MODEL = "sea_net"

#: The models ``hsim train`` trains on a task's demonstrations.
TASK_MODELS: tuple[str, ...] = tuple(k for k, m in MODELS.items() if m.trains_on_task)


def model_spec(kind: str) -> ModelSpec:
    """The row of ``kind`` (ValueError naming the known kinds otherwise)."""
    if kind not in MODELS:
        raise ValueError(f"unknown model kind {kind!r}; known: {sorted(MODELS)}")
    return MODELS[kind]


__all__ = ["MODELS", "ModelSpec", "TASK_MODELS", "THESIS_MODEL", "model_spec"]
