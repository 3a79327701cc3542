"""SiamFC geometry and correlation head."""

import pytest
import torch

from siamtrack.models.backbones.alexnet import AlexNet
from siamtrack.models.heads import XCorr, xcorr
from siamtrack.models.siamfc import SiamFC


@pytest.fixture(scope="module")
def alexnet():
    torch.manual_seed(0)
    return AlexNet(width=0.25).eval()


@pytest.mark.parametrize("size, expected", [(127, 6), (239, 20), (255, 22), (271, 24)])
def test_alexnet_output_sizes(alexnet, size, expected):
    assert alexnet.feature_size(size) == expected
    assert alexnet(torch.zeros(1, 3, size, size)).shape[-1] == expected


def test_alexnet_full_width_channels_and_stride():
    net = AlexNet()
    assert net.out_channels == 256 and net.total_stride == 8
    assert [f.stride for f in net.feature_info] == [4, 8]
    assert net.feature_size(255, "conv2") == 57 and net.feature_size(127, "conv2") == 25


def test_intermediate_maps_have_published_sizes(alexnet):
    out = alexnet.forward_intermediates(torch.zeros(1, 3, 255, 255), ("conv2", "conv5"))
    assert out["conv2"].shape[-1] == 57 and out["conv5"].shape[-1] == 22
    with pytest.raises(KeyError, match="conv9"):
        alexnet.forward_intermediates(torch.zeros(1, 3, 127, 127), ("conv9",))


def test_receptive_field_is_87():
    """Input pixels with a non-zero gradient for the central output cell of a 127 input."""
    net = AlexNet(width=0.25)
    for m in net.modules():  # positive weights, average pooling: every path counts
        if isinstance(m, torch.nn.Conv2d):
            torch.nn.init.constant_(m.weight, 0.01)
    net.pool1 = torch.nn.AvgPool2d(3, 2)
    net.pool2 = torch.nn.AvgPool2d(3, 2)
    net.eval()
    x = torch.ones(1, 3, 127, 127, requires_grad=True)
    net(x)[0, 0, 3, 3].backward()
    cols = (x.grad[0, 0].abs().sum(0) > 0).nonzero()
    assert cols.max() - cols.min() + 1 == 87


def slow_xcorr(kernel, features):
    b, c, h, w = features.shape
    k = kernel.shape[-1]
    out = torch.zeros(b, 1, h - k + 1, w - k + 1)
    for n in range(b):
        kern = kernel[0] if kernel.shape[0] == 1 else kernel[n]
        for i in range(h - k + 1):
            for j in range(w - k + 1):
                out[n, 0, i, j] = (features[n, :, i:i + k, j:j + k] * kern).sum()
    return out


def test_xcorr_matches_slow_loop_for_paired_and_shared_kernels():
    g = torch.Generator().manual_seed(1)
    feats = torch.randn(3, 4, 7, 7, generator=g)
    paired = torch.randn(3, 4, 3, 3, generator=g)
    shared = paired[:1]
    assert torch.allclose(xcorr(paired, feats), slow_xcorr(paired, feats), atol=1e-5)
    assert torch.allclose(xcorr(shared, feats), slow_xcorr(shared, feats), atol=1e-5)
    with pytest.raises(ValueError, match="kernel batch"):
        xcorr(torch.randn(2, 4, 3, 3), feats)


def test_xcorr_head_scale_and_bias():
    head = XCorr(out_scale=0.5)
    with torch.no_grad():
        head.bias.fill_(2.0)
    feats, kern = torch.ones(1, 2, 3, 3), torch.ones(1, 2, 3, 3)
    assert head(kern, feats).item() == pytest.approx(0.5 * 18 + 2.0)


def test_siamfc_response_size_and_channels_last_agree():
    torch.manual_seed(0)
    model = SiamFC(AlexNet(width=0.25), XCorr()).eval()
    z, x = torch.rand(2, 3, 127, 127) * 255, torch.rand(2, 3, 255, 255) * 255
    out = model(z, x)
    assert out.shape == (2, 1, 17, 17) and model.response_size(127, 255) == 17
    assert model.response_size(127, 239) == 15
    cl = model.to(memory_format=torch.channels_last)
    out_cl = cl(z.contiguous(memory_format=torch.channels_last), x.contiguous(memory_format=torch.channels_last))
    assert torch.allclose(out, out_cl, atol=1e-4 * out.abs().max().item())
