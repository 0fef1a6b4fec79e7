"""SEA Net, its backbone, losses and baselines: shapes, normalisation, hand-computed losses."""

from __future__ import annotations

import math

import pytest
import torch
import torch.nn.functional as F

from perception.networks.backbone import BackboneConfig, ResNet43Hourglass
from perception.networks.baselines import (RegressionConfig, RegressionNet, TransporterConfig, TransporterPickNet,
                                  YoloConfig, YoloDetector)
from perception.networks.losses import multi_output_pick_loss, pixel_targets, sea_net_loss
from perception.networks.sea_net import Batch, SeaNet, SeaNetConfig, argmax_uv

torch.set_num_threads(1)
W = 0.125  # tiny width for speed


def _batch(n: int = 2, k: int = 3, h: int = 32, w: int = 40) -> Batch:
    g = torch.Generator().manual_seed(0)
    kps = torch.rand(n, k, 2, generator=g) * torch.tensor([w - 1, h - 1])
    return Batch(torch.rand(n, 3, h, w, generator=g), kps, torch.arange(n) % k, torch.ones(n, k, dtype=torch.bool))


@pytest.mark.parametrize("hw", [(32, 40), (24, 16)])
def test_hourglass_shapes_any_multiple_of_8(hw):
    net = ResNet43Hourglass(BackboneConfig(out_channels=3, width=W))
    x = torch.rand(2, 3, *hw)
    logits, z = net.forward_features(x)
    assert logits.shape == (2, 3, *hw)
    assert z.shape == (2, net.bottleneck_channels, hw[0] // 8, hw[1] // 8)


def test_hourglass_full_width_channels_and_no_batchnorm_by_default():
    net = ResNet43Hourglass(BackboneConfig(out_channels=1))
    assert net.bottleneck_channels == 512
    assert net.stem[0].out_channels == 64
    assert not any(isinstance(m, torch.nn.BatchNorm2d) for m in net.modules())
    bn = ResNet43Hourglass(BackboneConfig(out_channels=1, width=W, batchnorm=True))
    assert any(isinstance(m, torch.nn.BatchNorm2d) for m in bn.modules())


def test_hourglass_rejects_bad_sizes_and_configs():
    net = ResNet43Hourglass(BackboneConfig(out_channels=1, width=W))
    with pytest.raises(ValueError, match="divisible by 8"):
        net(torch.rand(1, 3, 30, 32))
    with pytest.raises(ValueError, match="-1"):
        BackboneConfig(out_channels=1, width=-1)
    with pytest.raises(ValueError, match="'median'"):
        SeaNetConfig(pooling="median")


@pytest.mark.parametrize("radius", [None, 1])
def test_sea_net_outputs_shapes_and_normalisation(radius):
    k = 3
    torch.manual_seed(0)
    net = SeaNet(SeaNetConfig(num_keypoints=k, width=W, subpixel_radius=radius))
    b = _batch(k=k)
    logits, class_logits = net(b.images)
    assert logits.shape == (2, k, 32, 40) and class_logits.shape == (2, k)
    pred = net.predict(b.images)
    assert pred.pick_uv.shape == (2, 2) and pred.channel_uv.shape == (2, k, 2)
    assert pred.class_probs.shape == (2, k) and pred.chosen.shape == (2,) and pred.confidence.shape == (2,)
    idx = torch.arange(2)
    torch.testing.assert_close(pred.pick_uv, pred.channel_uv[idx, pred.chosen])
    # Against softmaxes computed by hand in float64 from the same logits (the network is deterministic in eval).
    with torch.no_grad():
        logits, class_logits = (t.double() for t in net(b.images))
    p = torch.exp(logits - logits.amax((2, 3), keepdim=True))
    p = p / p.sum((2, 3), keepdim=True)                                # (2, k, 32, 40), each channel sums to 1
    cls = torch.exp(class_logits - class_logits.amax(1, keepdim=True))
    cls = cls / cls.sum(1, keepdim=True)
    torch.testing.assert_close(pred.class_probs.double(), cls, rtol=0, atol=1e-5)
    assert pred.chosen.tolist() == cls.argmax(1).tolist()
    uv = torch.empty(2, k, 2, dtype=torch.float64)
    mass = torch.empty(2, k, dtype=torch.float64)
    interior = torch.ones(2, k, dtype=torch.bool)
    r = radius or 0
    for n in range(2):
        for j in range(k):
            v0, u0 = divmod(int(p[n, j].argmax()), 40)
            interior[n, j] = r <= u0 < 40 - r and r <= v0 < 32 - r
            win = p[n, j, max(v0 - r, 0):v0 + r + 1, max(u0 - r, 0):u0 + r + 1]
            vv, uu = torch.meshgrid(torch.arange(max(v0 - r, 0), min(v0 + r + 1, 32)),
                                    torch.arange(max(u0 - r, 0), min(u0 + r + 1, 40)), indexing="ij")
            mass[n, j] = win.sum()
            uv[n, j] = torch.stack([(win * uu).sum(), (win * vv).sum()]) / win.sum()
    assert radius is not None or interior.all()  # (a window cut by the border holds its inside pixels, once each)
    torch.testing.assert_close(pred.channel_uv.double(), uv, rtol=0, atol=1e-4)
    read_uv, read_mass = argmax_uv(logits.float(), radius)
    torch.testing.assert_close(pred.channel_uv, read_uv)
    torch.testing.assert_close(read_mass.double(), mass, rtol=1e-4, atol=1e-7)
    # the confidence is the chosen class's probability times the chosen channel's read-out mass
    torch.testing.assert_close(pred.confidence.double(), cls[idx, pred.chosen] * read_mass.double()[idx, pred.chosen],
                               rtol=1e-4, atol=1e-7)
    # The read-out's softmax is normalised over the whole image: a window covering all of a 5x5 map holds mass 1,
    # and adding a constant to a channel's logits (which a softmax ignores) changes nothing.
    small = torch.randn(2, k, 5, 5, generator=torch.Generator().manual_seed(1)) * 3.0
    small[..., 2, 2] = small.amax((2, 3)) + 1.0  # the argmax in the centre: the radius-2 window is the image
    uv5, mass5 = argmax_uv(small, subpixel_radius=2)
    torch.testing.assert_close(mass5, torch.ones(2, k), rtol=0, atol=1e-5)
    p5 = F.softmax(small.double().flatten(2), -1).reshape(2, k, 5, 5)
    grid = torch.arange(5.0, dtype=torch.float64)
    torch.testing.assert_close(uv5.double(), torch.stack([(p5.sum(2) * grid).sum(-1), (p5.sum(3) * grid).sum(-1)], -1),
                               rtol=0, atol=1e-5)
    shift = torch.tensor([-50.0, 0.0, 20.0])[:k].view(1, k, 1, 1)
    for rr in (None, 1):
        for a, c in zip(argmax_uv(small, rr), argmax_uv(small + shift, rr)):
            torch.testing.assert_close(a, c, rtol=0, atol=1e-5)


def test_class_head_reads_the_gripper_opening():
    """One image whose class is the gripper's state alone: only a head that reads the opening learns it."""
    torch.manual_seed(0)
    opening = torch.tensor([1.0, 0.95, 0.9, 0.85, 0.5, 0.4, 0.3, 0.2])  # open, then closing or closed
    labels = (opening < 0.8).long()
    images = torch.rand(1, 3, 16, 16).expand(len(opening), -1, -1, -1).contiguous()
    kps = torch.full((len(opening), 2, 2), 8.0)
    accuracy = {}
    for reads in (True, False):
        net = SeaNet(SeaNetConfig(num_keypoints=2, width=W, lam=10.0, gripper_input=reads))
        opt = torch.optim.Adam(net.optimizer_groups(1e-2))
        batch = Batch(images, kps, labels, torch.ones(len(opening), 2, dtype=torch.bool), opening if reads else None)
        for _ in range(80):  # enough for the batch norm's running statistics to settle (momentum 0.1)
            loss, _ = net.loss(batch)
            opt.zero_grad()
            loss.backward()
            opt.step()
        net.eval()
        accuracy[reads] = float((net.predict(images, gripper_opening=batch.gripper_opening).chosen == labels)
                                .float().mean())
    assert accuracy[True] == 1.0 and accuracy[False] <= 0.5
    with pytest.raises(ValueError, match="gripper"):
        SeaNet(SeaNetConfig(num_keypoints=2, width=W, gripper_input=True))(images)


def test_argmax_and_soft_argmax_read_out():
    logits = torch.full((1, 1, 8, 8), -30.0)
    logits[0, 0, 3, 5] = 0.0  # v=3, u=5
    uv, mass = argmax_uv(logits)
    assert uv.tolist() == [[[5.0, 3.0]]]
    logits[0, 0, 3, 6] = 0.0  # equal mass at u=6: soft-argmax halfway
    uv, mass = argmax_uv(logits, subpixel_radius=1)
    torch.testing.assert_close(uv, torch.tensor([[[5.5, 3.0]]]))
    assert abs(float(mass) - 1.0) < 1e-6


def test_a_read_out_window_over_the_border_counts_each_pixel_once():
    """A peak in a corner: the radius-2 window holds the 3x3 pixels inside the map, so its mass is theirs (at
    most 1, not the clamped window's repeats of the corner) and the soft-argmax stays between them."""
    logits = torch.full((1, 2, 6, 7), -30.0)
    logits[0, 0, 0, 0] = 0.0  # all the mass on the corner pixel
    logits[0, 1, 0, 0], logits[0, 1, 0, 1], logits[0, 1, 5, 6] = 0.0, 0.0, 0.0  # a third of it far away
    uv, mass = argmax_uv(logits, subpixel_radius=2)
    torch.testing.assert_close(mass, torch.tensor([[1.0, 2.0 / 3.0]]), rtol=0, atol=1e-6)
    torch.testing.assert_close(uv, torch.tensor([[[0.0, 0.0], [0.5, 0.0]]]), rtol=0, atol=1e-6)


def test_pick_loss_against_hand_computed_value():
    # 1 image, 2 channels, 2x2 pixels. Channel 0 logits [0, ln 3 | 0, 0], target pixel (u=1, v=0):
    # p = 3 / 6 -> CE = ln 2. Channel 1 uniform, target anywhere: CE = ln 4.
    logits = torch.tensor([[[[0.0, math.log(3.0)], [0.0, 0.0]], [[0.0, 0.0], [0.0, 0.0]]]])
    kps = torch.tensor([[[1.0, 0.0], [0.0, 1.0]]])
    loss = multi_output_pick_loss(logits, kps)
    assert abs(float(loss) - (math.log(2.0) + math.log(4.0))) < 1e-6
    # invisible channel 1 drops out
    loss_vis = multi_output_pick_loss(logits, kps, torch.tensor([[True, False]]))
    assert abs(float(loss_vis) - math.log(2.0)) < 1e-6
    # eq. 5.3, lambda = 1: class logits [0, 0] -> CE ln 2
    total, parts = sea_net_loss(logits, torch.zeros(1, 2), kps, torch.tensor([1]))
    assert abs(float(total) - (math.log(2.0) + math.log(4.0) + math.log(2.0))) < 1e-6
    assert abs(parts["class"] - math.log(2.0)) < 1e-6
    total2, _ = sea_net_loss(logits, torch.zeros(1, 2), kps, torch.tensor([1]), lam=0.5)
    assert abs(float(total2) - (math.log(8.0) + 0.5 * math.log(2.0))) < 1e-6


def test_gaussian_targets_normalised_and_centred():
    t = pixel_targets(torch.tensor([[[4.0, 2.5]]]), 8, 10, sigma_px=1.0).reshape(8, 10)
    assert abs(float(t.sum()) - 1.0) < 1e-6
    vs, us = torch.meshgrid(torch.arange(8.0), torch.arange(10.0), indexing="ij")
    assert abs(float((t * us).sum()) - 4.0) < 1e-3 and abs(float((t * vs).sum()) - 2.5) < 1e-2
    one_hot = pixel_targets(torch.tensor([[[4.0, 2.4]]]), 8, 10).reshape(8, 10)
    assert one_hot[2, 4] == 1.0 and one_hot.sum() == 1.0


def test_baselines_shapes_and_losses():
    b = _batch(k=2, h=32, w=32)
    for net in (TransporterPickNet(TransporterConfig(2, W)), RegressionNet(RegressionConfig(2, W)),
                YoloDetector(YoloConfig(2, W, box_px=12.5))):
        loss, parts = net.loss(b)
        assert loss.ndim == 0 and torch.isfinite(loss) and parts
        pred = net.predict(b.images)
        assert pred.pick_uv.shape == (2, 2) and pred.channel_uv.shape == (2, 2, 2)
        assert (pred.chosen == -1).all() and torch.isnan(pred.class_probs).all()
    assert TransporterPickNet(TransporterConfig(2, W))(b.images).shape == (2, 1, 32, 32)
    yolo = YoloDetector(YoloConfig(2, W, box_px=12.5))
    assert yolo(b.images).shape == (2, 3, 4, 4)
    boxes = yolo.boxes_uv(yolo.predict(b.images))
    torch.testing.assert_close(boxes[:, 2:] - boxes[:, :2], torch.full((2, 2), 12.5))


def test_resnet50_has_the_paper_block_layout():
    net = RegressionNet(RegressionConfig(2, 1.0))
    assert net.backbone.out_channels == 2048
    convs = sum(isinstance(m, torch.nn.Conv2d) for m in net.backbone.modules())
    assert convs == 1 + 3 * 16 + 4  # stem + 3 per bottleneck + 4 projections


def test_head_learning_rate_groups():
    net = SeaNet(SeaNetConfig(2, width=W, head_lr_scale=10.0))
    groups = net.optimizer_groups(1e-3)
    assert [g["lr"] for g in groups] == [1e-3, 1e-2]
    n_params = sum(p.numel() for g in groups for p in g["params"])
    assert n_params == sum(p.numel() for p in net.parameters())
    with pytest.raises(ValueError, match="0.0"):
        SeaNetConfig(head_lr_scale=0.0)


def test_head_norm_switch_and_eval_mode():
    plain = SeaNet(SeaNetConfig(2, width=W))
    normed = SeaNet(SeaNetConfig(2, width=W, head_norm=True))
    assert not any(isinstance(m, torch.nn.BatchNorm1d) for m in plain.modules())
    assert any(isinstance(m, torch.nn.BatchNorm1d) for m in normed.modules())
    normed.eval()
    pred = normed.predict(torch.rand(1, 3, 16, 16))  # a batch of one works with running statistics
    assert pred.class_probs.shape == (1, 2)


def test_head_norm_trains_on_a_batch_of_one():
    net = SeaNet(SeaNetConfig(2, width=W, head_norm=True))
    b = _batch(n=1, k=2)
    loss, _ = net.loss(b)
    loss.backward()
    assert torch.isfinite(loss)


def test_keypoint_attended_features_pool_under_each_softmax():
    from perception.networks.sea_net import keypoint_attended_features
    logits = torch.full((1, 2, 8, 8), -1e4)
    logits[0, 0, 5, 2] = 0.0  # channel 0 is certain: pixel (u=2, v=5), cell (0, 1) of the 4x4-pixel cells
    logits[0, 1] = 0.0        # channel 1 is uniform over the image
    feats = torch.arange(2 * 2 * 2, dtype=torch.float32).reshape(1, 2, 2, 2)  # (C=2, 2x2 cells)
    out = keypoint_attended_features(logits, feats).reshape(2, 2)
    assert torch.allclose(out[0], feats[0, :, 1, 0])           # the cell holding channel 0's pixel
    assert torch.allclose(out[1], feats[0].mean((1, 2)))        # uniform softmax: the plain average
    with pytest.raises(ValueError, match="integer multiple"):
        keypoint_attended_features(torch.zeros(1, 1, 8, 8), torch.zeros(1, 2, 3, 3))


def test_head_attend_reads_decoder_features_without_training_them():
    net = SeaNet(SeaNetConfig(3, width=W, head_attend=True, head_norm=True))
    plain = SeaNet(SeaNetConfig(3, width=W))
    hg = net.hourglass
    assert net.classifier.in_features == hg.bottleneck_channels + 3 * hg.quarter_channels
    assert plain.classifier.in_features == hg.bottleneck_channels
    b = _batch(n=2, k=3)
    logits, class_logits = net(b.images)
    assert logits.shape == (2, 3, 32, 40) and class_logits.shape == (2, 3)
    # the class loss trains the head and the encoder, never the decoder that makes the heatmaps
    F.cross_entropy(class_logits, b.labels).backward()
    assert net.classifier.weight.grad[:, hg.bottleneck_channels:].abs().sum() > 0  # it reads the attended features
    assert hg.stage5[0].conv1.weight.grad.abs().sum() > 0
    decoder = [hg.stage6, hg.stage7, hg.stage8, hg.stage9]
    assert all(p.grad is None or p.grad.abs().sum() == 0 for st in decoder for p in st.parameters())
