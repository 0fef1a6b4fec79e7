"""The generic training loop: a tiny run lowers the loss; checkpoints round-trip; frames map back."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from perception.keypoint_data import KeypointDataset, KeypointSample
from perception.sea_net import SeaNet, SeaNetConfig
from perception.synthetic import dual_target
from perception.training import (TrainConfig, evaluate, load_checkpoint, map_uv, predict_dataset, save_checkpoint,
                                 train_model)


def _tiny(n: int = 8) -> KeypointDataset:
    d = dual_target(n, 0, size=64)
    return d


def test_tiny_training_run_lowers_the_loss():
    data = _tiny(4)
    model = SeaNet(SeaNetConfig(2, width=0.125))
    res = train_model(model, data, TrainConfig(epochs=40, batch_size=4, lr=2e-3, input_hw=(32, 32),
                                               num_threads=1, progress=False, channels_last=True))
    assert res.epochs == 40 and res.steps == 40 and len(res.losses) == 40
    assert max(res.losses[-3:]) < 0.8 * res.losses[0], res.losses


def test_steps_budget_and_generic_dataset():
    data = _tiny(6)

    class Generic:  # any indexable of KeypointSample
        def __len__(self):
            return len(data)

        def __getitem__(self, i) -> KeypointSample:
            return data[i]

    model = SeaNet(SeaNetConfig(2, width=0.125))
    res = train_model(model, Generic(), TrainConfig(epochs=1, min_steps=5, batch_size=4, input_hw=(32, 32),
                                                   progress=False, shift_px=2))
    assert res.steps == 5 and res.epochs == 3
    with pytest.raises(ValueError, match="30"):
        TrainConfig(input_hw=(30, 32))


def test_predictions_come_back_in_the_dataset_frame(tmp_path):
    assert np.allclose(map_uv(np.array([[0.0, 0.0], [1.0, 3.0]]), (2.0, 2.0)), [[0.5, 0.5], [2.5, 6.5]])
    assert np.allclose(map_uv(map_uv(np.array([[7.0, 9.0]]), (0.5, 0.5)), (2.0, 2.0)), [[7.0, 9.0]])
    data = _tiny(4)
    model = SeaNet(SeaNetConfig(2, width=0.125, subpixel_radius=1))
    pred = predict_dataset(model, data, input_hw=(32, 32))
    assert pred.pick_uv.shape == (4, 2) and float(pred.pick_uv.max()) <= 63.5
    metrics, _ = evaluate(model, data, input_hw=(32, 32))
    assert 0.0 <= metrics.overall_lenient <= 1.0 and len(metrics.distances_px) == 4
    path = save_checkpoint(tmp_path / "m.pt", model, {"task": "dual-target"})
    loaded, meta = load_checkpoint(path)
    assert meta == {"task": "dual-target"} and loaded.config == model.config
    x = torch.rand(1, 3, 32, 32)
    torch.testing.assert_close(loaded(x)[0], model(x)[0])
    (tmp_path / "bad.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(ValueError, match="bad.pt"):
        load_checkpoint(tmp_path / "bad.pt")
