"""pysot's SiamRPN++ (``siamrpn_r50_l234_dwxcorr``, ``siamrpn_mobilev2_l234_dwxcorr``) imported key for key.

pysot's networks are re-stated here from its source (``models/backbone/resnet_atrous.py``,
``models/backbone/mobile_v2.py``, ``models/neck/neck.py``, ``models/head/rpn.py``,
``core/xcorr.py``) with random weights and perturbed BN statistics, saved as pysot
saves them, imported with ``siamtrack-import source=pysot``, and the bundle's
onnxruntime outputs compared with the re-stated network's forward pass.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from torch import nn

from siamtrack.export.importers import WeightImportError, import_weights
from test_import_weights import PysotDepthwiseRPN, TOL, randomise, real_looking_pair, rel_diff, sessions


# ----------------------------------------------------------------------------------------------
# pysot's resnet_atrous.resnet50
class PysotBottleneck(nn.Module):
    expansion = 4

    def __init__(self, inplanes, planes, stride=1, downsample=None, dilation=1):
        super().__init__()
        self.conv1 = nn.Conv2d(inplanes, planes, kernel_size=1, bias=False)
        self.bn1 = nn.BatchNorm2d(planes)
        padding = 2 - stride
        if downsample is not None and dilation > 1:
            dilation = dilation // 2
            padding = dilation
        if dilation > 1:
            padding = dilation
        self.conv2 = nn.Conv2d(planes, planes, kernel_size=3, stride=stride, padding=padding, bias=False,
                               dilation=dilation)
        self.bn2 = nn.BatchNorm2d(planes)
        self.conv3 = nn.Conv2d(planes, planes * 4, kernel_size=1, bias=False)
        self.bn3 = nn.BatchNorm2d(planes * 4)
        self.relu = nn.ReLU(inplace=True)
        self.downsample = downsample

    def forward(self, x):
        out = self.relu(self.bn1(self.conv1(x)))
        out = self.relu(self.bn2(self.conv2(out)))
        out = self.bn3(self.conv3(out))
        residual = self.downsample(x) if self.downsample is not None else x
        return self.relu(out + residual)


class PysotResNet(nn.Module):
    def __init__(self, layers=(3, 4, 6, 3), used_layers=(2, 3, 4)):
        super().__init__()
        self.inplanes = 64
        self.conv1 = nn.Conv2d(3, 64, kernel_size=7, stride=2, padding=0, bias=False)
        self.bn1 = nn.BatchNorm2d(64)
        self.relu = nn.ReLU(inplace=True)
        self.maxpool = nn.MaxPool2d(kernel_size=3, stride=2, padding=1)
        self.layer1 = self._make_layer(64, layers[0])
        self.layer2 = self._make_layer(128, layers[1], stride=2)
        self.used_layers = list(used_layers)
        self.layer3 = self._make_layer(256, layers[2], stride=1, dilation=2) if 3 in used_layers else None
        self.layer4 = self._make_layer(512, layers[3], stride=1, dilation=4) if 4 in used_layers else None

    def _make_layer(self, planes, blocks, stride=1, dilation=1):
        downsample = None
        if stride != 1 or self.inplanes != planes * 4:
            if stride == 1 and dilation == 1:
                downsample = nn.Sequential(nn.Conv2d(self.inplanes, planes * 4, kernel_size=1, stride=stride,
                                                     bias=False), nn.BatchNorm2d(planes * 4))
            else:
                dd, padding = (dilation // 2, dilation // 2) if dilation > 1 else (1, 0)
                downsample = nn.Sequential(nn.Conv2d(self.inplanes, planes * 4, kernel_size=3, stride=stride,
                                                     bias=False, padding=padding, dilation=dd),
                                           nn.BatchNorm2d(planes * 4))
        layers = [PysotBottleneck(self.inplanes, planes, stride, downsample, dilation=dilation)]
        self.inplanes = planes * 4
        layers += [PysotBottleneck(self.inplanes, planes, dilation=dilation) for _ in range(1, blocks)]
        return nn.Sequential(*layers)

    def forward(self, x):
        x_ = self.relu(self.bn1(self.conv1(x)))
        p1 = self.layer1(self.maxpool(x_))
        p2 = self.layer2(p1)
        p3 = self.layer3(p2) if self.layer3 is not None else p2
        p4 = self.layer4(p3) if self.layer4 is not None else p3
        out = [x_, p1, p2, p3, p4]
        return [out[i] for i in self.used_layers]


# ----------------------------------------------------------------------------------------------
# pysot's mobile_v2.MobileNetV2
class PysotInvertedResidual(nn.Module):
    def __init__(self, inp, oup, stride, expand_ratio, dilation=1):
        super().__init__()
        self.use_res_connect = stride == 1 and inp == oup
        padding = 2 - stride
        if dilation > 1:
            padding = dilation
        hidden = inp * expand_ratio
        self.conv = nn.Sequential(
            nn.Conv2d(inp, hidden, 1, 1, 0, bias=False), nn.BatchNorm2d(hidden), nn.ReLU6(inplace=True),
            nn.Conv2d(hidden, hidden, 3, stride, padding, dilation=dilation, groups=hidden, bias=False),
            nn.BatchNorm2d(hidden), nn.ReLU6(inplace=True),
            nn.Conv2d(hidden, oup, 1, 1, 0, bias=False), nn.BatchNorm2d(oup))

    def forward(self, x):
        return x + self.conv(x) if self.use_res_connect else self.conv(x)


class PysotMobileV2(nn.Sequential):
    def __init__(self, width_mult=1.0, used_layers=(3, 5, 7)):
        super().__init__()
        setting = [[1, 16, 1, 1, 1], [6, 24, 2, 2, 1], [6, 32, 3, 2, 1], [6, 64, 4, 1, 2], [6, 96, 3, 1, 2],
                   [6, 160, 3, 1, 4], [6, 320, 1, 1, 4]]
        input_channel = int(32 * width_mult)
        self.add_module("layer0", nn.Sequential(nn.Conv2d(3, input_channel, 3, 2, 0, bias=False),
                                                nn.BatchNorm2d(input_channel), nn.ReLU6(inplace=True)))
        last_dilation = 1
        self.used_layers = list(used_layers)
        for idx, (t, c, n, s, d) in enumerate(setting, start=1):
            output_channel = int(c * width_mult)
            layers = []
            for i in range(n):
                if i == 0:
                    dd = d if d == last_dilation else max(d // 2, 1)
                    layers.append(PysotInvertedResidual(input_channel, output_channel, s, t, dd))
                else:
                    layers.append(PysotInvertedResidual(input_channel, output_channel, 1, t, d))
                input_channel = output_channel
            last_dilation = d
            self.add_module(f"layer{idx}", nn.Sequential(*layers))

    def forward(self, x):
        outputs = []
        for idx in range(8):
            x = getattr(self, f"layer{idx}")(x)
            outputs.append(x)
        return [outputs[i] for i in self.used_layers]


# ----------------------------------------------------------------------------------------------
# pysot's neck.AdjustAllLayer and rpn.MultiRPN
class PysotAdjustLayer(nn.Module):
    def __init__(self, in_channels, out_channels, center_size=7):
        super().__init__()
        self.downsample = nn.Sequential(nn.Conv2d(in_channels, out_channels, kernel_size=1, bias=False),
                                        nn.BatchNorm2d(out_channels))
        self.center_size = center_size

    def forward(self, x):
        x = self.downsample(x)
        if x.size(3) < 20:
            left = (x.size(3) - self.center_size) // 2
            x = x[:, :, left:left + self.center_size, left:left + self.center_size]
        return x


class PysotAdjustAllLayer(nn.Module):
    def __init__(self, in_channels, out_channels, center_size=7):
        super().__init__()
        self.num = len(out_channels)
        if self.num == 1:
            self.downsample = PysotAdjustLayer(in_channels[0], out_channels[0], center_size)
        else:
            for i in range(self.num):
                self.add_module(f"downsample{i + 2}", PysotAdjustLayer(in_channels[i], out_channels[i], center_size))

    def forward(self, features):
        if self.num == 1:
            return self.downsample(features)
        return [getattr(self, f"downsample{i + 2}")(features[i]) for i in range(self.num)]


class PysotMultiRPN(nn.Module):
    def __init__(self, anchor_num, in_channels, weighted=False):
        super().__init__()
        self.weighted = weighted
        for i in range(len(in_channels)):
            self.add_module(f"rpn{i + 2}", PysotDepthwiseRPN(anchor_num, in_channels[i], in_channels[i]))
        if self.weighted:
            self.cls_weight = nn.Parameter(torch.ones(len(in_channels)))
            self.loc_weight = nn.Parameter(torch.ones(len(in_channels)))

    def forward(self, z_fs, x_fs):
        cls, loc = [], []
        for idx, (z_f, x_f) in enumerate(zip(z_fs, x_fs), start=2):
            c, l = getattr(self, f"rpn{idx}")(z_f, x_f)
            cls.append(c)
            loc.append(l)
        if self.weighted:
            cw, lw = F.softmax(self.cls_weight, 0), F.softmax(self.loc_weight, 0)
            return sum(cls[i] * cw[i] for i in range(len(cw))), sum(loc[i] * lw[i] for i in range(len(lw)))
        return sum(cls) / len(cls), sum(loc) / len(loc)


class PysotModelBuilder(nn.Module):
    """``ModelBuilder`` with ADJUST on, without its stored ``zf``: ``template(z)`` then ``track(x)`` in one call."""

    def __init__(self, backbone, neck, rpn_head):
        super().__init__()
        self.backbone, self.neck, self.rpn_head = backbone, neck, rpn_head

    def forward(self, z, x):
        return self.rpn_head(self.neck(self.backbone(z)), self.neck(self.backbone(x)))


YAML = """\
META_ARC: "{arc}"

BACKBONE:
    TYPE: "{backbone}"
    KWARGS:
{kwargs}
ADJUST:
    ADJUST: true
    TYPE: "AdjustAllLayer"
    KWARGS:
        in_channels: {adjust_in}
        out_channels: {adjust_out}

RPN:
    TYPE: 'MultiRPN'
    KWARGS:
        anchor_num: 5
        in_channels: {adjust_out}
        weighted: {weighted}

MASK:
    MASK: false

ANCHOR:
    STRIDE: 8
    RATIOS: [0.33, 0.5, 1, 2, 3]
    SCALES: [8]
    ANCHOR_NUM: 5

TRACK:
    TYPE: 'SiamRPNTracker'
    PENALTY_K: {penalty_k}
    WINDOW_INFLUENCE: {window}
    LR: {lr}
    EXEMPLAR_SIZE: 127
    INSTANCE_SIZE: 255
    BASE_SIZE: 8
    CONTEXT_AMOUNT: 0.5
"""

#: The two experiments as pysot publishes them, their adjust width cut to 64 for a cheap test (no layout
#: changes). ResNet-50 is compared at a 175 px search crop (score map 15×15; its 21×21 maps are still
#: wide enough that pysot's neck leaves them uncropped): half the cost of 255.
SEARCH = {"r50": 175, "mobilev2": 255}
CASES = {
    "r50": dict(arc="siamrpn_r50_l234_dwxcorr", backbone="resnet50", kwargs="        used_layers: [2, 3, 4]",
                adjust_in=[512, 1024, 2048], adjust_out=[64, 64, 64], weighted="true", penalty_k=0.05, window=0.42,
                lr=0.38),
    "mobilev2": dict(arc="siamrpn_mobilev2_l234_dwxcorr", backbone="mobilenetv2",
                     kwargs="        used_layers: [3, 5, 7]\n        width_mult: 1.4", adjust_in=[44, 134, 448],
                     adjust_out=[64, 64, 64], weighted="false", penalty_k=0.04, window=0.4, lr=0.5),
}


def _pysot_network(case: str) -> nn.Module:
    c = CASES[case]
    backbone = PysotResNet() if case == "r50" else PysotMobileV2(width_mult=1.4)
    net = PysotModelBuilder(backbone, PysotAdjustAllLayer(c["adjust_in"], c["adjust_out"]),
                            PysotMultiRPN(5, c["adjust_out"], weighted=c["weighted"] == "true"))
    if c["weighted"] == "true":
        with torch.no_grad():  # not the init's equal weights, so a mean in place of the softmax fails
            net.rpn_head.cls_weight.copy_(torch.tensor([0.3, -0.2, 0.9]))
            net.rpn_head.loc_weight.copy_(torch.tensor([-0.5, 0.4, 0.1]))
    return net


@pytest.fixture(scope="module", params=sorted(CASES))
def imported(request, tmp_path_factory):
    case = request.param
    folder = tmp_path_factory.mktemp(case)
    torch.manual_seed(5)
    net = _pysot_network(case).eval()
    randomise(net, *real_looking_pair(127, 175, rgb=False), seed=5, deep=True)
    net.eval()
    config = folder / "config.yaml"
    config.write_text(YAML.format(**CASES[case]))
    ckpt = folder / "model.pth"
    state = net.state_dict()
    if case == "mobilev2":  # a DistModule snapshot: `module.` prefixes inside {"state_dict": ...}
        state = {"epoch": 20, "state_dict": {f"module.{k}": v for k, v in state.items()}}
    torch.save(state, ckpt)
    out = folder / "bundle"
    meta, report = import_weights("pysot", ckpt, out, config=config, search_size=SEARCH[case])
    return case, net, meta, report, out


def test_siamrpnpp_bundle_reproduces_the_pysot_network(imported):
    case, net, meta, report, bundle = imported
    assert report.worst_rel <= TOL
    assert meta.family == {"r50": "siamrpnpp_r50", "mobilev2": "siamrpnpp_mobilenetv2"}[case]
    tpl, sea = sessions(bundle)
    names = [o.name for o in tpl.get_outputs()]
    assert names == [f"{k}_kernel_{level}" for level in range(3) for k in ("cls", "loc")]
    rng = np.random.default_rng(3)
    size = SEARCH[case]
    score = (size - 127) // 8 + 1 + 8  # pysot's tracker: (INSTANCE − EXEMPLAR) // STRIDE + 1 + BASE_SIZE
    for label, z, x in [("random", torch.from_numpy(rng.uniform(0, 255, (1, 3, 127, 127)).astype(np.float32)),
                         torch.from_numpy(rng.uniform(0, 255, (2, 3, size, size)).astype(np.float32))),
                        ("real-looking", *real_looking_pair(127, size, rgb=False))]:
        with torch.no_grad():  # pysot's xcorr_depthwise pairs kernel i with crop i: one crop per call
            refs = [net(z, x[i:i + 1]) for i in range(len(x))]
        cls_ref, loc_ref = (torch.cat(r) for r in zip(*refs))
        kernels = dict(zip(names, tpl.run(names, {"exemplar": z.numpy()})))
        cls, loc = sea.run(["cls", "loc"], {"search": x.numpy(), **kernels})
        assert cls.shape == (x.shape[0], 10, score, score) and loc.shape == (x.shape[0], 20, score, score)
        assert rel_diff(cls, cls_ref) <= TOL, label
        assert rel_diff(loc, loc_ref) <= TOL, label


def test_siamrpnpp_bundle_carries_pysots_conventions(imported):
    case, _, meta, _, _ = imported
    c = CASES[case]
    source = meta.to_dict()["source"]
    assert source["architecture"]["meta_arc"] == c["arc"] and source["architecture"]["used_layers"] == [
        [2, 3, 4], [3, 5, 7]][case == "mobilev2"]
    tracker = meta.to_dict()["tracker"]
    assert (tracker["penalty_k"], tracker["window_influence"], tracker["lr"]) == (c["penalty_k"], c["window"], c["lr"])
    inp = meta.to_dict()["input"]
    assert (inp["colour_order"], inp["range"]) == ("BGR", [0, 255])  # pysot feeds raw cv2 pixels
    assert meta.geometry.response_size == (SEARCH[case] - 127) // 8 + 9 and math.isclose(meta.geometry.context, 0.5)


def test_a_renamed_or_missing_key_of_a_siamrpnpp_checkpoint_is_named(tmp_path):
    torch.manual_seed(1)
    net = _pysot_network("mobilev2")
    config = tmp_path / "config.yaml"
    config.write_text(YAML.format(**CASES["mobilev2"]))
    state = net.state_dict()
    renamed = dict(state)
    renamed["neck.downsample3.downsample.0.weigth"] = renamed.pop("neck.downsample3.downsample.0.weight")
    torch.save(renamed, tmp_path / "renamed.pth")
    with pytest.raises(WeightImportError, match=r"missing key\(s\) 'neck.downsample3.downsample.0.weight'.*"
                                                r"unexpected key\(s\) 'neck.downsample3.downsample.0.weigth'"):
        import_weights("pysot", tmp_path / "renamed.pth", tmp_path / "out", config=config)
    shrunk = dict(state)
    shrunk["rpn_head.rpn4.cls.head.3.weight"] = shrunk["rpn_head.rpn4.cls.head.3.weight"][:5]
    torch.save(shrunk, tmp_path / "shrunk.pth")
    with pytest.raises(WeightImportError, match=r"'rpn_head.rpn4.cls.head.3.weight' has shape \[5, 64, 1, 1\], "
                                                r"expected \[10, 64, 1, 1\]"):
        import_weights("pysot", tmp_path / "shrunk.pth", tmp_path / "out", config=config)
    assert not (tmp_path / "out" / "bundle.json").exists()


@pytest.mark.parametrize("edit, message", [
    (lambda y: y.replace("in_channels: [44, 134, 448]", "in_channels: [44, 134, 440]"),
     r"ADJUST\.KWARGS\.in_channels is \[44, 134, 440\], but layers \[3, 5, 7\].*\[44, 134, 448\]"),
    (lambda y: y.replace("TYPE: 'MultiRPN'", "TYPE: 'DepthwiseRPN'"), r"RPN\.TYPE 'DepthwiseRPN' is not supported"),
    (lambda y: y.replace("used_layers: [3, 5, 7]", "used_layers: [5, 3, 7]"), r"used_layers \[5, 3, 7\] must be "
                                                                               r"increasing"),
    (lambda y: y.replace("BASE_SIZE: 8", "BASE_SIZE: 0"), r"expects a 17×17 score map"),
    (lambda y: y.replace("ADJUST: true", "ADJUST: false"), r"needs ADJUST\.ADJUST true"),
])
def test_bad_siamrpnpp_configs_are_refused_by_key(tmp_path, edit, message):
    config = tmp_path / "bad.yaml"
    config.write_text(edit(YAML.format(**CASES["mobilev2"])))
    with pytest.raises(WeightImportError, match=message):
        import_weights("pysot", tmp_path / "never_read.pth", tmp_path / "out", config=config)
