"""Coarse-fine fusion: map sizes from geometry, labels per stride, grid alignment, loss weights."""

import pytest
import torch
import torch.nn.functional as F
from hydra.utils import instantiate

from conftest import compose_train
from siamtrack.engine.tasks.scoremap import FusionTask
from siamtrack.losses import balanced_logistic_loss
from siamtrack.models.backbones.alexnet import AlexNet
from siamtrack.models.backbones.base import Backbone, FeatureInfo
from siamtrack.models.backbones.resnet22 import CIResNet
from siamtrack.models.fusion import SiamFusion, resample_to_grid
from siamtrack.models.heads import XCorr, xcorr, xcorr_fft
from siamtrack.targets.score_maps import balanced_weights, cell_positions, score_map_labels


class PoolPyramid(Backbone):
    """First channel average-pooled by 4 and by 8: a backbone whose correlations are plain template matching."""

    feature_info = [FeatureInfo("s4", 1, 4), FeatureInfo("s8", 1, 8)]

    def feature_size(self, input_size, layer=None):
        return input_size // (4 if layer == "s4" else 8)

    def forward_intermediates(self, x, layers):
        return {name: F.avg_pool2d(x[:, :1], 4 if name == "s4" else 8) for name in layers}


def fusion(backbone, weights=(0.5, 0.5)) -> SiamFusion:
    return SiamFusion(backbone, XCorr(out_scale=1e-4), XCorr(out_scale=1e-3), weights=weights)


@pytest.mark.parametrize("make", [lambda: AlexNet(width=0.125), lambda: CIResNet(width=0.125)],
                         ids=["alexnet", "ciresnet22"])
def test_map_sizes_come_from_the_backbone_geometry(make):
    torch.manual_seed(0)
    model = fusion(make()).eval()
    assert model.map_sizes(127, 255) == (33, 17) and model.map_sizes(127, 239) == (29, 15)
    assert model.total_stride == 4 and model.response_size(127, 255) == 33
    assert (model.shallow_stride, model.deep_stride) == (4, 8)
    with torch.no_grad():
        fused, shallow, deep = model(torch.rand(2, 3, 127, 127) * 255, torch.rand(2, 3, 255, 255) * 255)
    assert fused.shape == shallow.shape == (2, 1, 33, 33) and deep.shape == (2, 1, 17, 17)


def test_labels_per_stride_follow_eq_3_8():
    centred = torch.tensor([[127.5 - 20, 127.5 - 15, 40.0, 30.0]])
    # 4‖u − c‖ ≤ 16: a disc of radius 4 cells (49 cells); 8‖u − c‖ ≤ 16: radius 2 cells (13 cells)
    assert score_map_labels(centred, 33, 255, 4, 16).sum().item() == 49
    assert score_map_labels(centred, 17, 255, 8, 16).sum().item() == 13
    off = torch.tensor([[150.0, 80.0, 40.0, 30.0]])  # centre (170, 95): not on either grid
    shallow, deep = score_map_labels(off, 33, 255, 4, 16)[0, 0], score_map_labels(off, 17, 255, 8, 16)[0, 0]
    # every deep positive lies on a shallow positive (deep cell j sits on shallow cell 2j)
    assert torch.equal(shallow[::2, ::2] * deep, deep) and deep.sum() > 0
    # and both positive regions surround the same image point
    for labels, stride, size in ((shallow, 4, 33), (deep, 8, 17)):
        pos = cell_positions(size, 255, stride)
        ys, xs = labels.nonzero(as_tuple=True)
        assert abs(pos[xs].mean().item() - 170) <= stride / 2 and abs(pos[ys].mean().item() - 95) <= stride / 2


def test_resampling_puts_deep_cell_j_on_shallow_cell_2j():
    deep = torch.randn(2, 1, 17, 17)
    up = resample_to_grid(deep, 33, 8, 4)
    assert up.shape == (2, 1, 33, 33)
    assert torch.allclose(up[..., ::2, ::2], deep, atol=1e-6)
    assert torch.allclose(up[..., 1, 0], (deep[..., 0, 0] + deep[..., 1, 0]) / 2, atol=1e-6)
    with pytest.raises(ValueError, match="same crop extent"):
        resample_to_grid(deep, 34, 8, 4)


def test_fused_response_is_the_weighted_sum_on_the_shallow_grid():
    torch.manual_seed(0)
    model = fusion(AlexNet(width=0.125), weights=(0.3, 0.7)).eval()
    with torch.no_grad():
        fused, shallow, deep = model(torch.rand(1, 3, 127, 127) * 255, torch.rand(3, 3, 255, 255) * 255)
    assert torch.allclose(fused, 0.3 * shallow + 0.7 * resample_to_grid(deep, 33, 8, 4), atol=1e-5)


@pytest.mark.parametrize("make", [lambda: AlexNet(width=0.125), lambda: CIResNet(width=0.125)],
                         ids=["alexnet", "ciresnet22"])
def test_both_maps_look_at_the_same_crop_point(make):
    """Shallow cell u and deep cell j with 4(u − 16) = 8(j − 8) depend on search pixels centred on the
    same point, 32 px right of / 16 px above the crop centre (the receptive-field test of test_models)."""
    net = make()
    for m in net.modules():  # positive weights, average pooling: gradient support = receptive field
        if isinstance(m, torch.nn.Conv2d):
            torch.nn.init.constant_(m.weight, 0.01)
    for parent in list(net.modules()):
        for name, child in parent.named_children():
            if isinstance(child, torch.nn.MaxPool2d):
                setattr(parent, name, torch.nn.AvgPool2d(child.kernel_size, child.stride))
    model = fusion(net).eval()
    with torch.no_grad():
        kernels = model.template_branch(torch.ones(1, 3, 127, 127))
    centres = []
    for which, (row, col) in ((1, (12, 24)), (2, (6, 12))):
        x = torch.ones(1, 3, 255, 255, requires_grad=True)
        model.search_branch(x, *kernels)[which][0, 0, row, col].backward()
        support = x.grad[0, 0].abs() > 0
        rows, cols = support.any(1).nonzero(), support.any(0).nonzero()
        centres.append(((cols.min() + cols.max()).item() / 2, (rows.min() + rows.max()).item() / 2))
    # pixel index p covers [p, p + 1): the crop centre 127.5 is the middle of pixel 127
    assert centres[0] == centres[1] == (127 + 32, 127 - 16)


def test_off_centre_target_peaks_at_the_same_image_point_on_both_maps():
    g = torch.Generator().manual_seed(3)
    search = torch.randn(1, 3, 255, 255, generator=g)    # zero-mean texture everywhere
    cx, cy = 127 + 24, 127 - 16                           # target 24 px right, 16 px up
    exemplar = search[:, :, cy - 63:cy + 64, cx - 63:cx + 64]
    model = fusion(PoolPyramid(), weights=(0.5, 0.5))
    fused, shallow, deep = model(exemplar, search)
    points = []
    for resp, stride in ((shallow, 4), (deep, 8), (fused, 4)):
        size = resp.shape[-1]
        row, col = divmod(resp.flatten().argmax().item(), size)
        pos = cell_positions(size, 255, stride)
        points.append((pos[col].item(), pos[row].item()))
    assert points[0] == points[1] == points[2] == (127.5 + 24, 127.5 - 16)


def test_the_loss_is_weighted_with_stride_4_labels_on_the_shallow_map():
    torch.manual_seed(0)
    model = fusion(AlexNet(width=0.125))
    task = FusionTask(model, radius=16, loss_weights=(0.25, 2.0))
    g = torch.Generator().manual_seed(0)
    batch = {"exemplar": torch.rand(2, 3, 127, 127, generator=g) * 255,
             "search": torch.rand(2, 3, 175, 175, generator=g) * 255,  # 13x13 and 7x7 maps: cheap
             "box": torch.tensor([[80.0, 60.0, 40.0, 30.0], [50.0, 70.0, 30.0, 50.0]])}
    loss, stats = task.step(batch)
    assert loss.item() == pytest.approx(0.25 * stats["loss_shallow"] + 2.0 * stats["loss_deep"], rel=1e-5)
    with torch.no_grad():  # the shallow loss uses stride-4 labels on the 13x13 map
        _, shallow, _ = model(batch["exemplar"], batch["search"])
        labels = score_map_labels(batch["box"], 13, 175, 4, 16)
        ref = balanced_logistic_loss(shallow, labels, balanced_weights(labels))
    assert stats["loss_shallow"] == pytest.approx(ref.item(), rel=1e-4)


def test_config_builds_fusion_and_switches_backbone_by_config():
    cfg = compose_train("model=fusion")
    model = instantiate(cfg.model.net)
    assert isinstance(model, SiamFusion) and model.layers == ("conv2", "conv5")
    task = instantiate(cfg.model.task)(model=model)
    assert isinstance(task, FusionTask) and cfg.model.tracker.response_up == 8
    resnet = "model.net.backbone._target_=siamtrack.models.backbones.resnet22.CIResNet"
    res = instantiate(compose_train("model=fusion", resnet).model.net)
    assert res.layers == ("layer1", "layer2") and res.map_sizes(127, 255) == (33, 17)
    with pytest.raises(ValueError, match="two of"):
        SiamFusion(AlexNet(width=0.125), XCorr(), XCorr(), layers=("conv2", "conv9"))


def test_tensorboard_images_show_the_fused_response():
    torch.manual_seed(0)
    task = FusionTask(fusion(AlexNet(width=0.125)).eval())
    batch = {"exemplar": torch.rand(1, 3, 127, 127) * 255, "search": torch.rand(1, 3, 175, 175) * 255,
             "box": torch.tensor([[80.0, 60.0, 40.0, 30.0]])}
    grid = task.images(batch)["pairs"]
    assert grid.shape == (1, 3, 175, 3 * 175) and grid.min() >= 0 and grid.max() <= 1


@pytest.mark.parametrize("kernel_batch", [1, 2])
def test_fft_correlation_matches_the_direct_one_in_values_and_gradients(kernel_batch):
    g = torch.Generator().manual_seed(0)
    feats = torch.randn(2, 8, 29, 29, generator=g, requires_grad=True)
    kern = torch.randn(kernel_batch, 8, 13, 13, generator=g, requires_grad=True)
    direct, fast = xcorr(kern, feats), xcorr_fft(kern, feats)
    assert fast.shape == direct.shape == (2, 1, 17, 17)
    assert torch.allclose(fast, direct, atol=1e-4 * direct.abs().max().item())
    weights = torch.randn_like(direct)
    g_direct = torch.autograd.grad((direct * weights).sum(), (kern, feats))
    g_fast = torch.autograd.grad((fast * weights).sum(), (kern, feats))
    for a, b in zip(g_fast, g_direct):
        assert torch.allclose(a, b, atol=1e-4 * b.abs().max().item())
    head = XCorr(out_scale=0.5, fft_in_training=True)
    with torch.no_grad():
        trained = head.train()(kern, feats)
        exported = head.eval()(kern, feats)  # eval (and ONNX export) uses the plain convolution
    assert torch.allclose(trained, exported, atol=1e-4 * exported.abs().max().item())
