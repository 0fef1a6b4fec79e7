"""hsim's perception: pixels to decisions (camera model, SEA Net, datasets, metrics).

Public names are imported lazily, so that ``import perception`` (and
``perception.camera``) stay fast and do not load torch until a network is used.
"""

from __future__ import annotations

import importlib
from typing import Any

_LAZY: dict[str, str] = {
    # networks
    "BackboneConfig": "perception.backbone",
    "ResNet43Hourglass": "perception.backbone",
    "SeaNet": "perception.sea_net",
    "SeaNetConfig": "perception.sea_net",
    "Batch": "perception.sea_net",
    "PickPrediction": "perception.sea_net",
    "argmax_uv": "perception.sea_net",
    "TransporterPickNet": "perception.baselines",
    "TransporterConfig": "perception.baselines",
    "RegressionNet": "perception.baselines",
    "RegressionConfig": "perception.baselines",
    "YoloDetector": "perception.baselines",
    "YoloConfig": "perception.baselines",
    # losses
    "multi_output_pick_loss": "perception.losses",
    "sea_net_loss": "perception.losses",
    "pixel_targets": "perception.losses",
    # data
    "KeypointSample": "perception.keypoint_data",
    "KeypointDataset": "perception.keypoint_data",
    "KeypointDatasetLike": "perception.keypoint_data",
    "dual_target": "perception.synthetic",
    "sequential": "perception.synthetic",
    "simplified_sequential": "perception.synthetic",
    # metrics
    "keypoint_similarity": "perception.metrics",
    "oks": "perception.metrics",
    "oks_accuracy": "perception.metrics",
    "classification_accuracy": "perception.metrics",
    "pick_metrics": "perception.metrics",
    "PickMetrics": "perception.metrics",
    "save_box_plot": "perception.metrics",
    # training
    "TrainConfig": "perception.training",
    "TrainResult": "perception.training",
    "train_model": "perception.training",
    "evaluate": "perception.training",
    "predict_dataset": "perception.training",
    "build_model": "perception.training",
    "save_checkpoint": "perception.training",
    "load_checkpoint": "perception.training",
    "TrainState": "perception.train_state",
    "save_train_state": "perception.train_state",
    "load_train_state": "perception.train_state",
    # study
    "run_study": "perception.study",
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
