"""Importing peers' weights (siamfc-pytorch, pysot) into bundles.

Each peer network is re-stated here from its published code (siamfc-pytorch's
``Net(AlexNetV1(), SiamFC())``; pysot's ``ModelBuilder`` for
``siamrpn_alex_dwxcorr``: AlexNet(Legacy) + DepthwiseRPN) under its own
state-dict key names, given random weights and BN statistics, saved, imported,
and the bundle's graphs compared with the peer network's own forward.
"""

from __future__ import annotations

import json
import os
import math

import cv2
import numpy as np
import onnxruntime as ort
import pytest
import torch
import torch.nn.functional as F
from hydra import compose, initialize_config_dir
from torch import nn

from siamtrack.cli._hydra import CONFIG_DIR
from siamtrack.cli.import_weights import _import
from siamtrack.data.sequences import render_sequence
from siamtrack.data.synthetic import PairConfig, render_pair
from siamtrack.export.importers import WeightImportError, import_weights, load_source
from siamtrack.geometry import box_center, context_sizes, crop_square
from siamtrack.models.backbones.alexnet import AlexNet
from siamtrack.runtime import load_tracker
from siamtrack.runtime.bundle import sha256_file
from siamtrack.runtime.preprocess import mean_colour

TOL = 1e-4


# ----------------------------------------------------------------------------------------------
# siamfc-pytorch's network, re-stated (siamfc/backbones.py AlexNetV1, siamfc/heads.py SiamFC,
# siamfc/siamfc.py Net). `width` only shrinks the test copy; the published net is width 1.
class PeerBatchNorm(nn.BatchNorm2d):
    """siamfc-pytorch's ``_BatchNorm2d``: eps 1e-6, momentum 0.05."""

    def __init__(self, channels: int):
        super().__init__(channels, eps=1e-6, momentum=0.05)


class PeerAlexNetV1(nn.Module):
    def __init__(self, width: float = 1.0):
        super().__init__()
        c1, c2, c3, c4, c5 = (int(c * width) for c in (96, 256, 384, 384, 256))
        self.conv1 = nn.Sequential(nn.Conv2d(3, c1, 11, 2), PeerBatchNorm(c1), nn.ReLU(inplace=True),
                                   nn.MaxPool2d(3, 2))
        self.conv2 = nn.Sequential(nn.Conv2d(c1, c2, 5, 1, groups=2), PeerBatchNorm(c2), nn.ReLU(inplace=True),
                                   nn.MaxPool2d(3, 2))
        self.conv3 = nn.Sequential(nn.Conv2d(c2, c3, 3, 1), PeerBatchNorm(c3), nn.ReLU(inplace=True))
        self.conv4 = nn.Sequential(nn.Conv2d(c3, c4, 3, 1, groups=2), PeerBatchNorm(c4), nn.ReLU(inplace=True))
        self.conv5 = nn.Sequential(nn.Conv2d(c4, c5, 3, 1, groups=2))

    def forward(self, x):
        for layer in (self.conv1, self.conv2, self.conv3, self.conv4, self.conv5):
            x = layer(x)
        return x


class PeerSiamFCHead(nn.Module):
    def __init__(self, out_scale: float = 0.001):
        super().__init__()
        self.out_scale = out_scale

    def forward(self, z, x):
        nz = z.size(0)
        nx, c, h, w = x.size()
        out = F.conv2d(x.view(-1, nz * c, h, w), z, groups=nz)
        return out.view(nx, -1, out.size(-2), out.size(-1)) * self.out_scale


class PeerSiamFCNet(nn.Module):
    def __init__(self, backbone: nn.Module, head: nn.Module):
        super().__init__()
        self.backbone = backbone
        self.head = head

    def forward(self, z, x):
        return self.head(self.backbone(z), self.backbone(x))


# ----------------------------------------------------------------------------------------------
# pysot's siamrpn_alex_dwxcorr, re-stated (pysot/models/backbone/alexnet.py, head/rpn.py,
# core/xcorr.py xcorr_depthwise, model_builder.py with ADJUST and MASK off).
def _pysot_widths(width_mult: float) -> list[int]:
    return [int(c * width_mult) for c in (96, 256, 384, 384, 256)]


class PysotAlexNetLegacy(nn.Module):
    def __init__(self, width_mult: float = 1.0):
        super().__init__()
        c = [3, *_pysot_widths(width_mult)]
        self.features = nn.Sequential(
            nn.Conv2d(c[0], c[1], kernel_size=11, stride=2), nn.BatchNorm2d(c[1]),
            nn.MaxPool2d(kernel_size=3, stride=2), nn.ReLU(inplace=True),
            nn.Conv2d(c[1], c[2], kernel_size=5), nn.BatchNorm2d(c[2]),
            nn.MaxPool2d(kernel_size=3, stride=2), nn.ReLU(inplace=True),
            nn.Conv2d(c[2], c[3], kernel_size=3), nn.BatchNorm2d(c[3]), nn.ReLU(inplace=True),
            nn.Conv2d(c[3], c[4], kernel_size=3), nn.BatchNorm2d(c[4]), nn.ReLU(inplace=True),
            nn.Conv2d(c[4], c[5], kernel_size=3), nn.BatchNorm2d(c[5]))

    def forward(self, x):
        return self.features(x)


class PysotAlexNet(nn.Module):
    def __init__(self, width_mult: float = 1.0):
        super().__init__()
        c = [3, *_pysot_widths(width_mult)]
        self.layer1 = nn.Sequential(nn.Conv2d(c[0], c[1], kernel_size=11, stride=2), nn.BatchNorm2d(c[1]),
                                    nn.MaxPool2d(kernel_size=3, stride=2), nn.ReLU(inplace=True))
        self.layer2 = nn.Sequential(nn.Conv2d(c[1], c[2], kernel_size=5), nn.BatchNorm2d(c[2]),
                                    nn.MaxPool2d(kernel_size=3, stride=2), nn.ReLU(inplace=True))
        self.layer3 = nn.Sequential(nn.Conv2d(c[2], c[3], kernel_size=3), nn.BatchNorm2d(c[3]), nn.ReLU(inplace=True))
        self.layer4 = nn.Sequential(nn.Conv2d(c[3], c[4], kernel_size=3), nn.BatchNorm2d(c[4]), nn.ReLU(inplace=True))
        self.layer5 = nn.Sequential(nn.Conv2d(c[4], c[5], kernel_size=3), nn.BatchNorm2d(c[5]))

    def forward(self, x):
        for layer in (self.layer1, self.layer2, self.layer3, self.layer4, self.layer5):
            x = layer(x)
        return x


def pysot_xcorr_depthwise(x, kernel):
    batch, channel = kernel.size(0), kernel.size(1)
    x = x.view(1, batch * channel, x.size(2), x.size(3))
    kernel = kernel.view(batch * channel, 1, kernel.size(2), kernel.size(3))
    out = F.conv2d(x, kernel, groups=batch * channel)
    return out.view(batch, channel, out.size(2), out.size(3))


class PysotDepthwiseXCorr(nn.Module):
    def __init__(self, in_channels: int, hidden: int, out_channels: int, kernel_size: int = 3):
        super().__init__()
        self.conv_kernel = nn.Sequential(nn.Conv2d(in_channels, hidden, kernel_size=kernel_size, bias=False),
                                         nn.BatchNorm2d(hidden), nn.ReLU(inplace=True))
        self.conv_search = nn.Sequential(nn.Conv2d(in_channels, hidden, kernel_size=kernel_size, bias=False),
                                         nn.BatchNorm2d(hidden), nn.ReLU(inplace=True))
        self.head = nn.Sequential(nn.Conv2d(hidden, hidden, kernel_size=1, bias=False), nn.BatchNorm2d(hidden),
                                  nn.ReLU(inplace=True), nn.Conv2d(hidden, out_channels, kernel_size=1))

    def forward(self, kernel, search):
        return self.head(pysot_xcorr_depthwise(self.conv_search(search), self.conv_kernel(kernel)))


class PysotDepthwiseRPN(nn.Module):
    def __init__(self, anchor_num: int = 5, in_channels: int = 256, out_channels: int = 256):
        super().__init__()
        self.cls = PysotDepthwiseXCorr(in_channels, out_channels, 2 * anchor_num)
        self.loc = PysotDepthwiseXCorr(in_channels, out_channels, 4 * anchor_num)

    def forward(self, z_f, x_f):
        return self.cls(z_f, x_f), self.loc(z_f, x_f)


class PysotModel(nn.Module):
    """``ModelBuilder`` without its stored ``zf``: ``template(z)`` then ``track(x)`` in one call."""

    def __init__(self, backbone: nn.Module, rpn_head: nn.Module):
        super().__init__()
        self.backbone = backbone
        self.rpn_head = rpn_head

    def forward(self, z, x):
        return self.rpn_head(self.backbone(z), self.backbone(x))


PYSOT_YAML = """\
META_ARC: "siamrpn_alex_dwxcorr"

BACKBONE:
    TYPE: "{backbone}"
    KWARGS:
        width_mult: {width}

ADJUST:
    ADJUST: False

RPN:
    TYPE: 'DepthwiseRPN'
    KWARGS:
        anchor_num: 5
        in_channels: {channels}
        out_channels: {channels}

MASK:
    MASK: False

ANCHOR:
    STRIDE: 8
    RATIOS: [0.33, 0.5, 1, 2, 3]
    SCALES: [8]
    ANCHOR_NUM: 5

TRACK:
    TYPE: 'SiamRPNTracker'
    PENALTY_K: 0.16
    WINDOW_INFLUENCE: 0.40
    LR: 0.30
    EXEMPLAR_SIZE: 127
    INSTANCE_SIZE: 287
    BASE_SIZE: 0
    CONTEXT_AMOUNT: 0.5
"""


# ----------------------------------------------------------------------------------------------
def randomise(net: nn.Module, z: torch.Tensor, x: torch.Tensor, seed: int, deep: bool = False) -> nn.Module:
    """Random weights and BN statistics that keep activations alive.

    The running statistics come from one pass over ``(z, x)`` and are then
    perturbed. Channel 0 of every BN gets a running variance of 1e-5 and a
    scale that keeps its output at unit size; there the BN ``eps`` (1e-6 in
    siamfc-pytorch, 1e-5 in pysot) changes the output by about 30 %, so an
    importer with the wrong eps fails the comparison.

    ``deep``: for a deep network (pysot's SiamRPN++ backbones), which must stay
    well-conditioned in fp32: a random 17-block MobileNetV2 with unit BN scales
    and near-zero variances amplifies fp32 rounding to 20 % of its output
    (measured against fp64), which no export could match. BN scales in
    [0.3, 0.7], biases of std 0.1, variances of at least 0.01 and no eps probe
    keep both pysot networks within ~4e-7 of fp64.
    """
    gen = torch.Generator().manual_seed(seed)
    bns = [m for m in net.modules() if isinstance(m, nn.BatchNorm2d)]
    low, spread, bias_std, var_floor = (0.3, 0.4, 0.1, 1e-2) if deep else (0.5, 1.0, 0.5, 0.0)
    with torch.no_grad():
        for p in net.parameters():
            p.copy_((torch.rand(p.shape, generator=gen) * 2 - 1) * (3.0 / max(p[0].numel(), 1)) ** 0.5)
        for m in bns:
            m.reset_running_stats()
            m.momentum = None  # cumulative average: the statistics of this one pass
        net.train()
        net(z, x)
        for m in bns:
            m.momentum = 0.1
            m.weight.copy_(low + spread * torch.rand(m.weight.shape, generator=gen))
            m.bias.copy_(bias_std * torch.randn(m.bias.shape, generator=gen))
            m.running_mean.add_(0.2 * torch.randn(m.running_mean.shape, generator=gen) * m.running_var.sqrt())
            m.running_var.clamp_(min=var_floor).mul_(torch.exp(torch.rand(m.running_var.shape, generator=gen) - 0.5))
            if not deep:
                m.weight[0] *= (1e-5 / m.running_var[0]).sqrt()
                m.running_var[0] = 1e-5
            m.num_batches_tracked.fill_(1000)
    return net.eval()


def rel_diff(got: np.ndarray, ref: torch.Tensor) -> float:
    ref = ref.detach().numpy()
    assert got.shape == ref.shape
    return float(np.abs(got - ref).max() / max(np.abs(ref).max(), 1e-12))


def real_looking_pair(z_size: int, x_size: int, rgb: bool) -> tuple[torch.Tensor, torch.Tensor]:
    """A rendered exemplar/search pair as ``[1,3,Z,Z]``, ``[1,3,S,S]`` 0–255 floats in the source's order."""
    pair = render_pair(7, 3, PairConfig(exemplar_size=z_size, search_size=x_size))
    def to_input(img):
        img = img[:, :, ::-1] if rgb else img
        return torch.from_numpy(np.ascontiguousarray(img.transpose(2, 0, 1))[None].astype(np.float32))
    return to_input(pair["exemplar"]), to_input(pair["search"])


def sessions(bundle):
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = 1
    return [ort.InferenceSession(str(bundle / f"{g}.onnx"), opts, providers=["CPUExecutionProvider"])
            for g in ("template", "search")]


class Recording:
    """The tracker's real backend, keeping every input it was fed and output it gave."""

    def __init__(self, inner):
        self.inner, self.templates, self.searches = inner, [], []

    def template(self, exemplar):
        out = self.inner.template(exemplar)
        self.templates.append((exemplar.copy(), {k: v.copy() for k, v in out.items()}))
        return out

    def search(self, crops, template_outputs):
        out = self.inner.search(crops, template_outputs)
        self.searches.append((crops.copy(), {k: v.copy() for k, v in out.items()}))
        return out


def clip_frames():
    seq = render_sequence(seed=3, index=0, length=3)
    return seq, [seq.frame(i) for i in range(len(seq))]


# ----------------------------------------------------------------------------------------------
#: Search side the full-width siamfc-pytorch test exports at: the network is the same at any size,
#: and 175 (response 7×7) costs a third of 255 (the default, checked by import_defaults below).
SMALL_SEARCH = 175


@pytest.fixture(scope="module")
def siamfc_pytorch_bundle(tmp_path_factory):
    """The published width: siamfc-pytorch's Net(AlexNetV1(), SiamFC(0.001)) exactly."""
    torch.manual_seed(0)
    net = PeerSiamFCNet(PeerAlexNetV1(), PeerSiamFCHead(0.001))
    randomise(net, *real_looking_pair(127, SMALL_SEARCH, rgb=True), seed=1)
    folder = tmp_path_factory.mktemp("siamfc_pytorch")
    ckpt = folder / "siamfc_alexnet_e50.pth"
    torch.save(net.state_dict(), ckpt)
    meta, report = import_weights("siamfc-pytorch", ckpt, folder / "bundle", search_size=SMALL_SEARCH)
    return net, ckpt, folder / "bundle", meta, report


def test_siamfc_pytorch_bundle_reproduces_the_peer_network(siamfc_pytorch_bundle):
    net, _, bundle, meta, report = siamfc_pytorch_bundle
    assert report.worst_rel <= TOL
    tpl, sea = sessions(bundle)
    rng = np.random.default_rng(0)
    cases = [("random", torch.from_numpy(rng.uniform(0, 255, (1, 3, 127, 127)).astype(np.float32)),
              torch.from_numpy(rng.uniform(0, 255, (2, 3, SMALL_SEARCH, SMALL_SEARCH)).astype(np.float32))),
             ("real-looking", *real_looking_pair(127, SMALL_SEARCH, rgb=True))]
    for name, z, x in cases:
        with torch.no_grad():
            kernel_ref, response_ref = net.backbone(z), net(z, x)
        (kernel,) = tpl.run(["kernel"], {"exemplar": z.numpy()})
        (response,) = sea.run(["response"], {"search": x.numpy(), "kernel": kernel})
        assert rel_diff(kernel, kernel_ref) <= TOL, name
        assert rel_diff(response, response_ref) <= TOL, name
        assert response.shape == (x.shape[0], 1, 7, 7) and np.abs(response).max() > 0


def test_siamfc_pytorch_bundle_carries_the_source_conventions(siamfc_pytorch_bundle):
    _, ckpt, bundle, typed, _ = siamfc_pytorch_bundle
    meta = typed.to_dict()  # the bundle.json content
    assert json.loads((bundle / "bundle.json").read_text()) == meta
    assert meta["family"] == "siamfc" and meta["head"]["type"] == "score_map"
    assert meta["input"] == {"layout": "NCHW", "colour_order": "RGB", "range": [0, 255],
                             "mean": [0.0, 0.0, 0.0], "std": [1.0, 1.0, 1.0]}
    assert meta["geometry"] == {"exemplar_size": 127, "search_size": SMALL_SEARCH, "total_stride": 8,
                                "response_size": 7, "context": 0.5}
    assert meta["tracker"] == {"scale_num": 3, "scale_step": 1.0375, "scale_penalty": 0.9745, "scale_lr": 0.59,
                               "window_influence": 0.176, "response_up": 16, "min_scale": 0.2, "max_scale": 5.0}
    source = meta["source"]
    assert source["importer"] == "siamfc-pytorch" and source["sha256"] == sha256_file(ckpt)
    assert source["path"] == "../siamfc_alexnet_e50.pth" and source["config"] is None  # relative to the bundle
    assert source["architecture"]["channels"] == [96, 256, 384, 384, 256]
    assert source["architecture"]["bn_eps"] == 1e-6 and source["options"] == {"out_scale": 0.001}
    assert "checkpoint" not in source  # that key means a siamtrack checkpoint to siamtrack-bench


def test_import_defaults_are_the_sources(siamfc_pytorch_bundle, pysot_files):
    """Without a search_size, siamfc-pytorch tracks at 255 (17×17) and pysot's AlexNet at 287 (21×21)."""
    imported = load_source("siamfc-pytorch", siamfc_pytorch_bundle[1])
    assert imported.spec.search_size == 255 and imported.model.response_size(127, 255) == 17
    _, config, ckpt = pysot_files
    imported = load_source("pysot", ckpt, config=config)
    assert (imported.spec.exemplar_size, imported.spec.search_size) == (127, 287)
    assert imported.model.response_size(127, 287) == 21


def test_runtime_feeds_an_rgb_source_rgb_crops_from_bgr_frames(siamfc_pytorch_bundle):
    """load_tracker gets BGR frames; what reaches the graphs must be the RGB crop the peer was trained on,
    and the graphs' outputs must be the peer network's on it."""
    net, _, bundle, _, _ = siamfc_pytorch_bundle
    seq, frames = clip_frames()
    tracker = load_tracker(bundle, threads=1)
    tracker.backend = recording = Recording(tracker.backend)
    box = np.asarray(seq.boxes[0], dtype=np.float64)
    tracker.init(frames[0], box)
    tracker.update(frames[1])

    rgb = cv2.cvtColor(frames[0], cv2.COLOR_BGR2RGB)
    s_z, _ = context_sizes(box[2], box[3], 0.5, 127, SMALL_SEARCH)
    expected = crop_square(rgb, tuple(box_center(box)), s_z, 127, mean_colour(rgb)).transpose(2, 0, 1)
    exemplar, template_out = recording.templates[0]
    assert np.array_equal(exemplar[0], expected.astype(np.float32))
    bgr_crop = crop_square(frames[0], tuple(box_center(box)), s_z, 127, mean_colour(frames[0])).transpose(2, 0, 1)
    assert not np.array_equal(exemplar[0], bgr_crop.astype(np.float32))  # the frame's channels differ

    crops, search_out = recording.searches[0]
    assert crops.shape == (3, 3, SMALL_SEARCH, SMALL_SEARCH)
    with torch.no_grad():
        kernel_ref = net.backbone(torch.from_numpy(exemplar))
        response_ref = net.head(kernel_ref, net.backbone(torch.from_numpy(crops)))
    assert rel_diff(template_out["kernel"], kernel_ref) <= TOL
    assert rel_diff(search_out["response"], response_ref) <= TOL


# ----------------------------------------------------------------------------------------------
def _pysot_case(folder, backbone: str = "alexnetlegacy", width: float = 0.125, seed: int = 2,
                wrap: bool = False):
    torch.manual_seed(seed)
    body = PysotAlexNetLegacy(width) if backbone == "alexnetlegacy" else PysotAlexNet(width)
    channels = _pysot_widths(width)[-1]
    net = PysotModel(body, PysotDepthwiseRPN(5, channels, channels))
    randomise(net, *real_looking_pair(127, 191, rgb=False), seed=seed)  # BN statistics of small crops: cheap
    config = folder / "config.yaml"
    config.write_text(pysot_yaml(backbone, width))
    state = net.state_dict()
    if wrap:  # a training snapshot of a DataParallel model
        state = {"epoch": 20, "state_dict": {f"module.{k}": v for k, v in state.items()}}
    ckpt = folder / "model.pth"
    torch.save(state, ckpt)
    return net, config, ckpt


def pysot_yaml(backbone: str = "alexnetlegacy", width: float = 0.125) -> str:
    channels = _pysot_widths(width)[-1]
    return PYSOT_YAML.format(backbone=backbone, width=width, channels=channels)


@pytest.fixture(scope="module")
def pysot_files(tmp_path_factory):
    """pysot's published siamrpn_alex_dwxcorr config at width_mult 0.125, and a random model for it."""
    return _pysot_case(tmp_path_factory.mktemp("pysot"))


@pytest.fixture(scope="module")
def pysot_bundle(pysot_files, tmp_path_factory):
    net, config, ckpt = pysot_files
    out = tmp_path_factory.mktemp("pysot_bundle")
    meta, report = import_weights("pysot", ckpt, out, config=config)
    return net, config, ckpt, out, meta, report


def _pysot_refs(net, z, x):
    with torch.no_grad():  # pysot's xcorr_depthwise pairs kernel i with crop i: one crop per call
        refs = [net(z, x[i:i + 1]) for i in range(len(x))]
    return tuple(torch.cat(r) for r in zip(*refs))


def test_pysot_bundle_reproduces_the_peer_network(pysot_bundle):
    net, _, _, bundle, _, report = pysot_bundle
    assert report.worst_rel <= TOL
    rng = np.random.default_rng(1)
    tpl, sea = sessions(bundle)
    for name, z, x in [("random", torch.from_numpy(rng.uniform(0, 255, (1, 3, 127, 127)).astype(np.float32)),
                        torch.from_numpy(rng.uniform(0, 255, (2, 3, 287, 287)).astype(np.float32))),
                       ("real-looking", *real_looking_pair(127, 287, rgb=False))]:
        cls_ref, loc_ref = _pysot_refs(net, z, x)
        kernels = dict(zip(["cls_kernel", "loc_kernel"], tpl.run(["cls_kernel", "loc_kernel"],
                                                                  {"exemplar": z.numpy()})))
        cls, loc = sea.run(["cls", "loc"], {"search": x.numpy(), **kernels})
        assert cls.shape == (x.shape[0], 10, 21, 21) and loc.shape == (x.shape[0], 20, 21, 21)
        assert rel_diff(cls, cls_ref) <= TOL, name
        assert rel_diff(loc, loc_ref) <= TOL, name


def test_pysot_alexnet_key_layout_in_a_dataparallel_snapshot(tmp_path):
    """pysot's ``alexnet`` (layer1 … layer5) names, saved as a training snapshot of a DataParallel model."""
    net, config, ckpt = _pysot_case(tmp_path, "alexnet", seed=4, wrap=True)
    imported = load_source("pysot", ckpt, config=config, search_size=191)  # small crops: the mapping is the test
    assert imported.architecture["backbone"] == "alexnet"
    z, x = real_looking_pair(127, 191, rgb=False)
    cls_ref, loc_ref = _pysot_refs(net, z, x)
    with torch.no_grad():
        cls, loc = imported.model(z, x)
    assert cls.shape[-1] == 9 and rel_diff(cls.numpy(), cls_ref) <= TOL and rel_diff(loc.numpy(), loc_ref) <= TOL


def test_pysot_bundle_carries_the_source_conventions(pysot_bundle):
    _, config, ckpt, bundle, typed, _ = pysot_bundle
    meta = typed.to_dict()  # the bundle.json content
    assert meta["family"] == "siamrpn" and meta["head"]["type"] == "rpn"
    assert meta["input"]["colour_order"] == "BGR" and meta["input"]["range"] == [0, 255]
    assert meta["geometry"] == {"exemplar_size": 127, "search_size": 287, "total_stride": 8,
                                "response_size": 21, "context": 0.5}
    assert meta["tracker"] == {"penalty_k": 0.16, "window_influence": 0.40, "lr": 0.30, "min_size": 10.0,
                               "top_k": 0, "nms_iou": 0.5}
    anchors = meta["anchors"]
    assert anchors["score_size"] == 21 and anchors["num_anchors"] == 5 and anchors["stride"] == 8
    assert anchors["ratios"] == [0.33, 0.5, 1.0, 2.0, 3.0] and anchors["scales"] == [8.0]
    boxes = np.asarray(anchors["boxes"]).reshape(5, 21, 21, 4)
    # pysot's grid: cell i at -(21 // 2) * 8 + 8 * i from the crop centre, anchor-major rows
    assert np.array_equal(boxes[2, 0, :, 0], -80 + 8 * np.arange(21))
    assert np.array_equal(boxes[2, :, 0, 1], -80 + 8 * np.arange(21))
    source = meta["source"]
    assert source["importer"] == "pysot" and source["sha256"] == sha256_file(ckpt)
    relative = os.path.relpath(config, bundle)  # bundle.json names no machine's folders
    assert source["config"] == {"path": relative, "sha256": sha256_file(config)} and not relative.startswith("/")
    assert source["architecture"]["channels"] == [12, 32, 48, 48, 32]


def pysot_anchor_shapes(stride=8, ratios=(0.33, 0.5, 1, 2, 3), scales=(8,)):
    """pysot/utils/anchor.py ``Anchors.generate_anchors``, re-stated: integer-truncated sides."""
    out = []
    for r in ratios:
        ws = int(math.sqrt(stride * stride / r))
        hs = int(ws * r)
        out += [(ws * s, hs * s) for s in scales]
    return out


def test_pysot_bundle_has_pysots_truncated_anchor_shapes(pysot_bundle):
    meta = pysot_bundle[4].to_dict()
    assert meta["anchors"]["rounding"] == "pysot"
    boxes = np.asarray(meta["anchors"]["boxes"]).reshape(5, -1, 4)
    assert [tuple(b[0, 2:]) for b in boxes] == [tuple(map(float, s)) for s in pysot_anchor_shapes()]
    assert pysot_anchor_shapes()[0] == (104, 32)  # hand value: int(sqrt(64 / 0.33)) = 13, int(13 * 0.33) = 4


def test_runtime_feeds_a_bgr_source_bgr_crops(pysot_bundle):
    net, _, _, bundle, _, _ = pysot_bundle
    seq, frames = clip_frames()
    tracker = load_tracker(bundle, threads=1)
    tracker.backend = recording = Recording(tracker.backend)
    box = np.asarray(seq.boxes[0], dtype=np.float64)
    tracker.init(frames[0], box)
    tracker.update(frames[1])
    s_z, _ = context_sizes(box[2], box[3], 0.5, 127, 287)
    expected = crop_square(frames[0], tuple(box_center(box)), s_z, 127, mean_colour(frames[0])).transpose(2, 0, 1)
    exemplar, kernels = recording.templates[0]
    assert np.array_equal(exemplar[0], expected.astype(np.float32))
    crops, outputs = recording.searches[0]
    with torch.no_grad():
        cls_ref, loc_ref = net(torch.from_numpy(exemplar), torch.from_numpy(crops))
    assert rel_diff(outputs["cls"], cls_ref) <= TOL and rel_diff(outputs["loc"], loc_ref) <= TOL


# ----------------------------------------------------------------------------------------------
def _small_siamfc_pytorch(seed: int = 5) -> tuple[PeerSiamFCNet, dict]:
    torch.manual_seed(seed)
    net = PeerSiamFCNet(PeerAlexNetV1(width=0.25), PeerSiamFCHead())
    return net, dict(net.state_dict())


def _save(tmp_path, obj, name="bad.pth"):
    path = tmp_path / name
    torch.save(obj, path)
    return path


def test_malformed_siamfc_pytorch_checkpoints_are_refused_by_key(tmp_path, pysot_files):
    net, state = _small_siamfc_pytorch()
    load_source("siamfc-pytorch", _save(tmp_path, state, "good.pth"))  # the unedited one imports

    missing = {k: v for k, v in state.items() if k != "backbone.conv3.1.running_var"}
    with pytest.raises(WeightImportError, match=r"bad\.pth.*missing key.*'backbone\.conv3\.1\.running_var'"):
        load_source("siamfc-pytorch", _save(tmp_path, missing))

    ungrouped = dict(state, **{"backbone.conv4.0.weight": torch.zeros(96, 96, 3, 3)})
    with pytest.raises(WeightImportError, match=r"'backbone\.conv4\.0\.weight' has shape \[96, 96, 3, 3\], "
                                                r"expected \[96, 48, 3, 3\]"):
        load_source("siamfc-pytorch", _save(tmp_path, ungrouped))

    extra = dict(state, **{"head.bias": torch.zeros(1)})
    with pytest.raises(WeightImportError, match=r"unexpected key.*'head\.bias'"):
        load_source("siamfc-pytorch", _save(tmp_path, extra))

    no_conv = {k: v for k, v in state.items() if not k.startswith("backbone.conv2.0")}
    with pytest.raises(WeightImportError, match=r"missing key 'backbone\.conv2\.0\.weight'"):
        load_source("siamfc-pytorch", _save(tmp_path, no_conv))

    nan = dict(state, **{"backbone.conv5.0.bias": torch.full_like(state["backbone.conv5.0.bias"], float("nan"))})
    with pytest.raises(WeightImportError, match=r"'backbone\.conv5\.0\.bias' holds non-finite"):
        load_source("siamfc-pytorch", _save(tmp_path, nan))

    # pysot's network is not siamfc-pytorch's: named, not loaded half-way
    with pytest.raises(WeightImportError, match=r"model\.pth: missing key 'backbone\.conv1\.0\.weight'"):
        load_source("siamfc-pytorch", pysot_files[2])


def test_pickled_code_corrupt_and_foreign_files_are_refused_by_file(tmp_path):
    net, state = _small_siamfc_pytorch()
    pickled = _save(tmp_path, net, "whole_module.pth")  # torch.save(net): pickles the classes
    with pytest.raises(WeightImportError, match=r"whole_module\.pth carries pickled code.*PeerSiamFCNet"):
        load_source("siamfc-pytorch", pickled)
    good = _save(tmp_path, state, "good.pth")
    truncated = tmp_path / "truncated.pth"
    truncated.write_bytes(good.read_bytes()[:1000])
    with pytest.raises(WeightImportError, match=r"truncated\.pth cannot be read"):
        load_source("siamfc-pytorch", truncated)
    with pytest.raises(WeightImportError, match=r"list\.pth holds a list, not a state_dict"):
        load_source("siamfc-pytorch", _save(tmp_path, [1, 2], "list.pth"))
    with pytest.raises(WeightImportError, match=r"entry 'epoch' is a int"):
        load_source("siamfc-pytorch", _save(tmp_path, dict(state, epoch=3), "with_epoch.pth"))
    with pytest.raises(WeightImportError, match=r"nowhere\.pth does not exist"):
        load_source("siamfc-pytorch", tmp_path / "nowhere.pth")
    with pytest.raises(WeightImportError, match=r"unknown source 'siamrpn\+\+'"):
        load_source("siamrpn++", good)
    with pytest.raises(WeightImportError, match=r"takes no option.*out_scale"):
        load_source("pysot", good, config=tmp_path / "c.yaml", out_scale=0.01)
    with pytest.raises(WeightImportError, match=r"takes no config file"):
        load_source("siamfc-pytorch", good, config=tmp_path / "c.yaml")
    with pytest.raises(WeightImportError, match=r"needs config="):
        load_source("pysot", good)


@pytest.mark.parametrize("edit, message", [
    (lambda y: y.replace('TYPE: "alexnetlegacy"', 'TYPE: "resnet18"'), r"BACKBONE\.TYPE 'resnet18' is not supported"),
    (lambda y: y.replace("ADJUST: False", "ADJUST: True"), r"ADJUST\.ADJUST is true"),
    (lambda y: y.replace("    BASE_SIZE: 0\n", ""), r"expects a 29×29 score map.*BASE_SIZE 8"),
    (lambda y: y.replace("in_channels: 32", "in_channels: 256"), r"RPN\.KWARGS\.in_channels is 256.*gives 32"),
    (lambda y: y.replace("ANCHOR_NUM: 5", "ANCHOR_NUM: 3"), r"ANCHOR\.ANCHOR_NUM is 3"),
    (lambda y: y.replace("LR: 0.30", "LR: fast"), r"TRACK\.LR must be a number"),
    (lambda y: y.replace("PENALTY_K", "PENALTY_Q"), r"unknown key\(s\) \['TRACK\.PENALTY_Q'\]"),
    (lambda y: y.replace("TYPE: 'SiamRPNTracker'", "TYPE: 'SiamRPNLTTracker'"), r"TRACK\.TYPE 'SiamRPNLTTracker'"),
    (lambda y: y.replace("width_mult:", "widthmult:"), r"unknown key\(s\) \['BACKBONE\.KWARGS\.widthmult'\]"),
    (lambda y: y + "EVIL: !!python/object/apply:os.system ['true']\n", r"bad\.yaml is not plain YAML"),
])
def test_bad_pysot_configs_are_refused_by_key(tmp_path, pysot_files, edit, message):
    config = tmp_path / "bad.yaml"
    config.write_text(edit(pysot_yaml()))
    with pytest.raises(WeightImportError, match=message):
        load_source("pysot", pysot_files[2], config=config)


def test_pysot_checkpoint_of_another_width_is_refused_by_key(tmp_path, pysot_files):
    config = tmp_path / "wider.yaml"
    config.write_text(pysot_yaml(width=0.25))
    with pytest.raises(WeightImportError, match=r"model\.pth does not match pysot's ModelBuilder.*"
                                                r"'backbone\.features\.0\.weight' has shape \[12, 3, 11, 11\], "
                                                r"expected \[24, 3, 11, 11\]"):
        load_source("pysot", pysot_files[2], config=config)


# ----------------------------------------------------------------------------------------------
def _compose_import(*overrides: str):
    with initialize_config_dir(config_dir=CONFIG_DIR, version_base="1.3"):
        return compose("import", overrides=list(overrides))


def test_cli_logs_the_parity_report_and_the_bundle(tmp_path, caplog, pysot_files):
    _, config, ckpt = pysot_files
    out = tmp_path / "cli_bundle"
    args = ("source=pysot", f"checkpoint={ckpt}", f"config={config}", f"output={out}")
    _import(_compose_import(*args, "search_size=191", "+tracker.window_influence=0.3"))
    text = caplog.text
    assert "parity vs PyTorch" in text and "synthetic pair search cls N=3" in text
    assert f"wrote bundle {out.resolve()} (pysot -> siamrpn, BGR 0-255, search 191, response 9x9)" in text
    assert json.loads((out / "bundle.json").read_text())["tracker"]["window_influence"] == 0.3
    with pytest.raises(SystemExit, match=r"error: unknown tracker option\(s\) \['scale_lr'\]"):
        _import(_compose_import(*args, "+tracker.scale_lr=0.3"))
    with pytest.raises(SystemExit, match=r"window_influence.*\n.*nothing was written"):  # the runtime's own check
        _import(_compose_import(*args, "output=" + str(tmp_path / "never"), "+tracker.window_influence=2"))
    assert not (tmp_path / "never").exists()
    with pytest.raises(SystemExit, match="usage: siamtrack-import"):
        _import(_compose_import())


def test_alexnet_options_keep_the_default_network():
    """The importers' AlexNet options leave siamtrack's own AlexNet as it was: same tensors, same init."""
    torch.manual_seed(0)
    default = AlexNet(width=0.25)
    torch.manual_seed(0)
    explicit = AlexNet(width=0.25, channels=None, groups=2, conv5_bn=False, bn_eps=1e-5)
    assert {k: v.shape for k, v in default.state_dict().items()} == \
           {k: v.shape for k, v in explicit.state_dict().items()}
    assert all(torch.equal(default.state_dict()[k], v) for k, v in explicit.state_dict().items())
    assert "conv5.weight" in default.state_dict()  # a bare conv, as before
    pysot_like = AlexNet(channels=[24, 64, 96, 96, 64], groups=1, conv5_bn=True)
    assert pysot_like.conv2[0].groups == 1 and isinstance(pysot_like.conv5[1], nn.BatchNorm2d)
    with pytest.raises(ValueError, match="divisible by groups=2"):
        AlexNet(channels=[25, 64, 96, 96, 64])
