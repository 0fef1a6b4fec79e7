"""The generic training loop: a tiny run lowers the loss; checkpoints round-trip; frames map back."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from perception.data.keypoint_data import KeypointDataset, KeypointSample
from perception.networks.sea_net import PickPrediction, SeaNet, SeaNetConfig
from perception.data.synthetic import dual_target
from perception.learning.training import (TrainConfig, evaluate, load_checkpoint, map_uv, predict_dataset, save_checkpoint,
                                 train_model)


class _BrightestPixel(torch.nn.Module):
    """A stand-in pick model: every channel answers the input's brightest pixel; the label picks the channel."""

    kind = "test"

    def __init__(self) -> None:
        super().__init__()
        self.unused = torch.nn.Parameter(torch.zeros(1))

    def predict(self, images: torch.Tensor, labels: torch.Tensor | None = None) -> PickPrediction:
        n, _, _h, w = images.shape
        flat = images.sum(1).flatten(1).argmax(1)
        uv = torch.stack([flat % w, flat // w], -1).float()
        chosen = labels.long()
        return PickPrediction(uv, chosen, torch.ones(n), torch.nn.functional.one_hot(chosen, 2).float(),
                              torch.stack([uv, uv], 1))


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

    def counted(model):  # count the optimiser steps the loop really takes (one loss per step)
        calls = []
        loss = model.loss
        model.loss = lambda batch: calls.append(len(batch.images)) or loss(batch)
        return model, calls

    # 6 frames in batches of 4: 2 steps per epoch; min_steps 5 raises 1 epoch to 5 steps over 3 epochs
    model, calls = counted(SeaNet(SeaNetConfig(2, width=0.125)))
    res = train_model(model, Generic(), TrainConfig(epochs=1, min_steps=5, batch_size=4, input_hw=(32, 32),
                                                   progress=False, shift_px=2))
    assert res.steps == 5 and res.epochs == 3 and len(res.losses) == 3
    assert calls == [4, 2, 4, 2, 4]  # every frame once per epoch, the last epoch cut at the budget
    # max_steps caps 10 epochs (20 steps) at exactly 3 steps
    model, calls = counted(SeaNet(SeaNetConfig(2, width=0.125)))
    res = train_model(model, data, TrainConfig(epochs=10, max_steps=3, batch_size=4, input_hw=(32, 32),
                                               progress=False))
    assert res.steps == 3 and len(calls) == 3 and res.epochs == 2 and len(res.losses) == 2
    with pytest.raises(ValueError, match="30"):
        TrainConfig(input_hw=(30, 32))


def test_predictions_come_back_in_the_dataset_frame(tmp_path):
    assert np.allclose(map_uv(np.array([[0.0, 0.0], [1.0, 3.0]]), (2.0, 2.0)), [[0.5, 0.5], [2.5, 6.5]])
    assert np.allclose(map_uv(map_uv(np.array([[7.0, 9.0]]), (0.5, 0.5)), (2.0, 2.0)), [[7.0, 9.0]])
    # 64x64 frames with one white 2x2 block at dataset pixels (2a..2a+1, 2b..2b+1): at the 32x32 input it is the
    # single pixel (a, b), which a stand-in model reads out; back in the dataset frame that is the block's
    # centre (2a + 0.5, 2b + 0.5).
    blocks_ab = np.array([[3, 5], [10, 20], [31, 0], [17, 29]])
    images = np.zeros((4, 64, 64, 3), np.uint8)
    for i, (a, b) in enumerate(blocks_ab):
        images[i, 2 * b:2 * b + 2, 2 * a:2 * a + 2] = 255
    centres = (2.0 * blocks_ab + 0.5).astype(np.float32)
    labels = np.array([0, 1, 1, 0])
    kps = np.stack([centres, centres + np.float32([3.0, 0.0])], 1)  # channel 1 is 3 px right of the block
    kps[labels == 1] = kps[labels == 1][:, ::-1]                     # the labelled channel is on the block
    dots = KeypointDataset(images, kps, labels, np.ones((4, 2), bool), np.zeros(4, np.int64), ("a", "b"))
    reader = _BrightestPixel()
    pred = predict_dataset(reader, dots, input_hw=(32, 32))
    np.testing.assert_allclose(pred.pick_uv.numpy(), centres, atol=1e-5)
    np.testing.assert_allclose(pred.channel_uv.numpy(), np.stack([centres, centres], 1), atol=1e-5)
    assert pred.chosen.tolist() == labels.tolist()
    metrics, _ = evaluate(reader, dots, input_hw=(32, 32))
    np.testing.assert_allclose(metrics.distances_px, 0.0, atol=1e-5)
    assert metrics.overall_strict == 1.0 and metrics.classification == 1.0
    # each channel is scored against its own keypoint: the labelled one is on the block, the other 3 px off
    assert metrics.per_head_strict == (0.5, 0.5)
    data = _tiny(4)
    model = SeaNet(SeaNetConfig(2, width=0.125, subpixel_radius=1))
    path = save_checkpoint(tmp_path / "m.pt", model, {"task": "dual-target"})
    loaded, meta = load_checkpoint(path)
    assert meta == {"task": "dual-target"} and loaded.config == model.config
    x = torch.rand(1, 3, 32, 32)
    torch.testing.assert_close(loaded(x)[0], model(x)[0])
    (tmp_path / "bad.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(ValueError, match="bad.pt"):
        load_checkpoint(tmp_path / "bad.pt")
