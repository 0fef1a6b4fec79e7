"""hsim's perception: pixels to decisions (camera model, SEA Net, datasets, metrics).

Public names are imported lazily, so that ``import perception`` (and
``perception.geometry.camera``) stay fast and do not load torch until a network is used.
"""

from __future__ import annotations

import importlib
from typing import Any

_LAZY: dict[str, str] = {
    # networks
    "BackboneConfig": "perception.networks.backbone",
    "ResNet43Hourglass": "perception.networks.backbone",
    "SeaNet": "perception.networks.sea_net",
    "SeaNetConfig": "perception.networks.sea_net",
    "Batch": "perception.networks.sea_net",
    "PickPrediction": "perception.networks.sea_net",
    "argmax_uv": "perception.networks.sea_net",
    "TransporterPickNet": "perception.networks.baselines",
    "TransporterConfig": "perception.networks.baselines",
    "RegressionNet": "perception.networks.baselines",
    "RegressionConfig": "perception.networks.baselines",
    "YoloDetector": "perception.networks.baselines",
    "YoloConfig": "perception.networks.baselines",
    # losses
    "multi_output_pick_loss": "perception.networks.losses",
    "sea_net_loss": "perception.networks.losses",
    "pixel_targets": "perception.networks.losses",
    # data
    "KeypointSample": "perception.data.keypoint_data",
    "KeypointDataset": "perception.data.keypoint_data",
    "KeypointDatasetLike": "perception.data.keypoint_data",
    "dual_target": "perception.data.synthetic",
    "sequential": "perception.data.synthetic",
    "simplified_sequential": "perception.data.synthetic",
    # metrics
    "keypoint_similarity": "perception.data.metrics",
    "oks": "perception.data.metrics",
    "oks_accuracy": "perception.data.metrics",
    "classification_accuracy": "perception.data.metrics",
    "pick_metrics": "perception.data.metrics",
    "PickMetrics": "perception.data.metrics",
    "save_box_plot": "perception.data.metrics",
    # training
    "TrainConfig": "perception.learning.training",
    "TrainResult": "perception.learning.training",
    "train_model": "perception.learning.training",
    "evaluate": "perception.learning.training",
    "predict_dataset": "perception.learning.training",
    "build_model": "perception.learning.training",
    "save_checkpoint": "perception.learning.training",
    "load_checkpoint": "perception.learning.training",
    "TrainState": "perception.learning.train_state",
    "save_train_state": "perception.learning.train_state",
    "load_train_state": "perception.learning.train_state",
    # study
    "run_study": "perception.studies.study",
}

__all__ = sorted(_LAZY)


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'perception' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
