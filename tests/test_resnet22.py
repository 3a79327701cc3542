"""CIResNet-22 geometry (sizes, stride, receptive field, no padding bias) and SiamResNet22 from config."""

import pytest
import torch
from hydra.utils import instantiate

from conftest import compose_train
from siamtrack.models.backbones.resnet22 import CIResNet
from siamtrack.models.heads import XCorr
from siamtrack.models.siamfc import SiamFC


@pytest.fixture(scope="module")
def narrow():
    torch.manual_seed(0)
    return CIResNet(width=0.125).eval()


@pytest.mark.parametrize("size, expected", [(127, 5), (239, 19), (255, 21), (271, 23)])
def test_output_sizes(narrow, size, expected):
    assert narrow.feature_size(size) == expected
    assert narrow(torch.zeros(1, 3, size, size)).shape[-1] == expected


def test_published_layers_sizes_channels_and_strides():
    net = CIResNet()  # full width: cheap to build, not run
    assert net.out_channels == 512 and net.total_stride == 8
    assert [(f.name, f.channels, f.stride) for f in net.feature_info] == [
        ("stem", 64, 4), ("layer1", 256, 4), ("layer2", 512, 8)]
    assert [net.feature_size(127, n) for n in ("stem", "layer1", "layer2")] == [30, 24, 5]
    assert [net.feature_size(255, n) for n in ("stem", "layer1", "layer2")] == [62, 56, 21]
    assert len(net.stages[0]) == 3 and len(net.stages[1]) == 4 + 1  # 4 units + the 2x2 max-pool
    assert not net.stages[1][-1].last_relu and all(u.last_relu for u in net.stages[0])


def test_intermediate_maps_match_feature_size(narrow):
    x = torch.zeros(1, 3, 255, 255)
    out = narrow.forward_intermediates(x, ("stem", "layer1", "layer2"))
    for name, fmap in out.items():
        assert fmap.shape[-1] == narrow.feature_size(255, name), name
    assert set(narrow.forward_intermediates(x, ("layer1",))) == {"layer1"}
    with pytest.raises(KeyError, match="layer9"):
        narrow.forward_intermediates(x, ("layer9",))


def test_siamresnet22_response_is_17_for_127_255(narrow):
    model = SiamFC(narrow, XCorr(out_scale=0.1)).eval()
    assert model.response_size(127, 255) == 17 and model.response_size(127, 239) == 15
    with torch.no_grad():
        out = model(torch.rand(2, 3, 127, 127) * 255, torch.rand(2, 3, 255, 255) * 255)
    assert out.shape == (2, 1, 17, 17)


def test_receptive_field_is_93():
    """Input pixels with a non-zero gradient for the central output cell of a 127 exemplar."""
    net = CIResNet(width=0.125)
    for m in net.modules():  # positive weights and average pooling: every path counts, ReLU never blocks
        if isinstance(m, torch.nn.Conv2d):
            torch.nn.init.constant_(m.weight, 0.01)
    for parent in list(net.modules()):
        for name, child in parent.named_children():
            if isinstance(child, torch.nn.MaxPool2d):
                setattr(parent, name, torch.nn.AvgPool2d(2, 2))
    net.eval()
    x = torch.ones(1, 3, 127, 127, requires_grad=True)
    net(x)[0, 0, 2, 2].backward()
    support = x.grad[0, 0].abs() > 0
    rows, cols = support.any(1).nonzero(), support.any(0).nonzero()
    assert cols.max() - cols.min() + 1 == 93 and rows.max() - rows.min() + 1 == 93
    # and it is centred on the exemplar centre: the 5x5 map's centre cell looks at pixels 17..109
    assert (cols.min().item(), cols.max().item()) == (17, 109)


def test_cropping_inside_residual_removes_every_padded_feature(narrow):
    """Features depend on image pixels only: a crop 8 px (one stride) smaller per side gives the same
    features minus one border cell, even at the border (padding would change those)."""
    torch.manual_seed(1)
    big = torch.rand(1, 3, 255, 255) * 255
    small = big[:, :, 8:-8, 8:-8]
    layers = ("layer1", "layer2")
    with torch.no_grad():
        f_big = narrow.forward_intermediates(big, layers)
        f_small = narrow.forward_intermediates(small, layers)
    for name, cells in (("layer1", 2), ("layer2", 1)):  # 8 px = 2 cells at stride 4, 1 at stride 8
        ref = f_big[name][:, :, cells:-cells, cells:-cells]
        assert f_small[name].shape == ref.shape
        assert torch.allclose(f_small[name], ref, rtol=1e-4, atol=1e-4 * ref.abs().max().item()), name


def test_deeper_and_wider_variants_are_config_changes():
    cfg = compose_train("model=siamresnet22", "model.net.backbone.blocks=[3,6]",
                        "model.net.backbone.planes=[96,192]", "model.net.backbone.width=0.125")
    net = instantiate(cfg.model.net).backbone
    assert len(net.stages[1]) == 6 + 1 and net.out_channels == round(192 * 0.125) * 4
    # two more CIR units crop 2 px more each from the stride-8 map
    assert net.feature_size(255) == 17 and net(torch.zeros(1, 3, 255, 255)).shape[-1] == 17
    with pytest.raises(ValueError, match="one positive entry per stage"):
        CIResNet(blocks=(3,), planes=(64, 128))


def test_config_builds_siamfc_on_ciresnet_with_the_tiny_width():
    cfg = compose_train("model=siamresnet22")
    model = instantiate(cfg.model.net)
    assert cfg.model.family == "siamresnet22" and isinstance(model.backbone, CIResNet)
    assert model.backbone.out_channels == 64 and model.total_stride == 8  # width 0.125 from experiment=tiny
