"""pysot's SiamRPN++ backbones, in pysot's own layouts (so pysot's checkpoints load key for key).

pysot's ResNet-50 (``resnet_atrous``) and MobileNetV2 (``mobile_v2``) are not
torchvision's networks: their stems and downsampling convs differ, so neither
pysot's checkpoints nor torchvision's ImageNet weights load into the other's
definition unchanged. The facts matched here (pysot's source):

ResNet-50 (``resnet_atrous.resnet50``), stride 8:
    conv1 7×7 s2 with padding 0; max-pool 3 s2 p1; layer2's first block has its
    3×3 conv (stride 2) at padding 0; the downsample of layers 2–4 is a 3×3 conv
    (layer2 s2 p0, layer3 s1 p1 d1, layer4 s1 p2 d2), not torchvision's 1×1;
    layer3 / layer4 dilate by 2 / 4, their first block by half that (1 / 2),
    padding = dilation. Every other module is torchvision's Bottleneck ResNet-50,
    so the network is built by torchvision's constructor and these convs replaced.
    Maps: ``layer2`` (512), ``layer3`` (1024), ``layer4`` (2048), all stride 8;
    127 → 15×15, 255 → 31×31.

MobileNetV2 (``mobile_v2.MobileNetV2``), stride 8:
    channels ``int(c · width)`` (pysot runs width 1.4), ReLU6; ``layer0`` is a 3×3
    s2 conv with padding 0; every inverted residual has its 1×1 expansion conv,
    also at t = 1; a depth-wise 3×3 conv has padding ``2 − stride`` (0 at stride
    2), or its dilation when dilated; stages 4 and 6 have stride 1 with dilations
    (2, 2, 4, 4 for stages 4–7), a stage's first block taking half the dilation
    when it changes. Maps ``layer1`` … ``layer7`` (pysot's SiamRPN++ uses 3, 5, 7:
    44/134/448 channels at width 1.4, 32/96/320 at 1.0); 127 → 15×15, 255 → 31×31.
"""

from __future__ import annotations

import re

import torch
from torch import nn

from siamtrack.models.backbones.base import Backbone, FeatureInfo
from siamtrack.models.backbones.layers import EvalBatchNorm2d, ImageNetInput
from siamtrack.models.backbones.mobilenet import STAGE_ENDS
from siamtrack.models.pretrained import Layout, PretrainedWeights, load_pretrained
from siamtrack.torchvision_loader import load_torchvision

__all__ = ["PysotMobileNetV2", "PysotResNet50"]


def _pysot_layout(prefix_drop: tuple[str, ...] = ()) -> Layout:
    """pysot's own keys (a ``pretrained_models/`` file, or a whole tracker's ``backbone.*``, stripped first)."""
    return Layout("pysot", rename=lambda key: key, drop=lambda key: key.startswith(prefix_drop))


class PysotResNet50(Backbone):
    """pysot's ``resnet_atrous.resnet50`` (see the module docstring), maps ``layer2`` … ``layer4``.

    Assembled from torchvision's ``Bottleneck`` blocks (the module names and
    keys of torchvision's and pysot's ResNets), with pysot's stem, paddings,
    dilations and 3×3 downsample convs.

    Args:
        last_layer: The last map built (``layer2``, ``layer3`` or ``layer4``).
        width: Multiplier of every layer's width (1.0: ResNet-50; pysot's weights need 1.0).
        pretrained: Weights in pysot's layout (``pretrained_models/resnet50.model``), or ``None``.
        bn_eval: BatchNorm always in eval mode (pysot's training keeps the backbone's BN in eval mode).
        imagenet_input: Normalise the BGR 0–255 input for ImageNet weights (pysot feeds raw pixels: false).
    """

    def __init__(self, last_layer: str = "layer4", width: float = 1.0, pretrained: str | None = None,
                 bn_eval: bool = True, imagenet_input: bool = False):
        super().__init__()
        Bottleneck = load_torchvision("the pysot ResNet-50 backbone").models.resnet.Bottleneck
        names = ("layer2", "layer3", "layer4")
        if last_layer not in names:
            raise ValueError(f"PysotResNet50 last_layer={last_layer!r} must be one of {list(names)}")
        if not width > 0:
            raise ValueError(f"PysotResNet50 width must be positive, got {width}")
        norm = EvalBatchNorm2d if bn_eval else nn.BatchNorm2d
        stem = max(1, int(64 * width))
        self.input = ImageNetInput() if imagenet_input else nn.Identity()
        self.conv1 = nn.Conv2d(3, stem, 7, 2, 0, bias=False)
        self.bn1, self.relu, self.maxpool = norm(stem), nn.ReLU(inplace=True), nn.MaxPool2d(3, 2, 1)
        inplanes = stem
        # (name, blocks, planes, stride, first block's dilation, later blocks' dilation, downsample kernel/pad/dil)
        plan = (("layer1", 3, 64, 1, 1, 1, (1, 0, 1)), ("layer2", 4, 128, 2, 1, 1, (3, 0, 1)),
                ("layer3", 6, 256, 1, 1, 2, (3, 1, 1)), ("layer4", 3, 512, 1, 2, 4, (3, 2, 2)))
        keep = ("layer1", *names[:names.index(last_layer) + 1])
        self.feature_info = []
        for name, blocks, planes, stride, first, later, (k, pad, dil) in plan[:len(keep)]:
            planes = max(1, int(planes * width))
            down = nn.Sequential(nn.Conv2d(inplanes, planes * 4, k, stride, pad, dil, bias=False), norm(planes * 4))
            layer = [Bottleneck(inplanes, planes, stride, down, dilation=first, norm_layer=norm)]
            if name == "layer2":
                layer[0].conv2.padding = (0, 0)  # pysot: padding 2 − stride at the strided 3×3 conv
            layer += [Bottleneck(planes * 4, planes, dilation=later, norm_layer=norm) for _ in range(blocks - 1)]
            setattr(self, name, nn.Sequential(*layer))
            inplanes = planes * 4
            if name != "layer1":
                self.feature_info.append(FeatureInfo(name, inplanes, 8))
        self.pretrained: PretrainedWeights | None = None
        if pretrained:
            cut = tuple(f"{n}." for n in names if n not in keep) + ("fc.",)
            self.pretrained = load_pretrained(self, pretrained, [_pysot_layout(cut)], strip=("backbone.",))

    def forward_intermediates(self, x: torch.Tensor, layers: tuple[str, ...]) -> dict[str, torch.Tensor]:
        x = self.layer1(self.maxpool(self.relu(self.bn1(self.conv1(self.input(x))))))
        return self.run_stages(x, [f.name for f in self.feature_info], layers)


#: pysot's stride-8 inverted-residual stages (t, c, n, s, dilation).
_PYSOT_STAGES = ((1, 16, 1, 1, 1), (6, 24, 2, 2, 1), (6, 32, 3, 2, 1), (6, 64, 4, 1, 2), (6, 96, 3, 1, 2),
                 (6, 160, 3, 1, 4), (6, 320, 1, 1, 4))


class _InvertedResidual(nn.Module):
    """pysot's block: 1×1 expansion (always), 3×3 depth-wise, 1×1 projection, in one flat ``conv`` Sequential."""

    def __init__(self, inp: int, oup: int, stride: int, expand: int, dilation: int, norm: type[nn.BatchNorm2d]):
        super().__init__()
        hidden = inp * expand
        padding = dilation if dilation > 1 else 2 - stride
        self.residual = stride == 1 and inp == oup
        self.conv = nn.Sequential(
            nn.Conv2d(inp, hidden, 1, bias=False), norm(hidden), nn.ReLU6(inplace=True),
            nn.Conv2d(hidden, hidden, 3, stride, padding, dilation=dilation, groups=hidden, bias=False),
            norm(hidden), nn.ReLU6(inplace=True),
            nn.Conv2d(hidden, oup, 1, bias=False), norm(oup))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x + self.conv(x) if self.residual else self.conv(x)


def _tonylins_into_pysot(last_stage: int) -> Layout:
    """ImageNet MobileNetV2 (the ``mobilenet_v2`` offline file, width 1.0) → pysot's layout.

    tonylins' ``features.k`` is pysot's block ``layer<stage>.<i>`` (same
    weights; pysot only pads and dilates differently). tonylins' t = 1 block has
    no expansion conv: pysot's ``layer1.0.conv.0`` / ``.1`` are set to an exact
    identity (1×1 identity conv, BN with unit variance): its input is a ReLU6
    output in [0, 6], so the ReLU6 after it changes nothing. The final 1×1 conv
    (``features.18``) and stages after ``last_stage`` are dropped.
    """
    first = {}
    for stage, end in enumerate(STAGE_ENDS, start=1):
        start = end - _PYSOT_STAGES[stage - 1][2] + 1
        for k in range(start, end + 1):
            first[k] = (stage, k - start)
    expanded = {"0": "0", "1": "1", "3": "3", "4": "4", "6": "6", "7": "7"}
    plain = {"0": "3", "1": "4", "3": "6", "4": "7"}

    def rename(key: str) -> str | None:
        if key.startswith("features.0."):
            return "layer0." + key[len("features.0."):]
        found = re.fullmatch(r"features\.(\d+)\.conv\.(\d+)\.(.+)", key)
        if found is None:
            return None
        block, index, leaf = int(found.group(1)), found.group(2), found.group(3)
        stage, i = first[block]
        table = plain if block == 1 else expanded
        return f"layer{stage}.{i}.conv.{table[index]}.{leaf}" if index in table else None

    def dropped(key: str) -> bool:
        found = re.match(r"features\.(\d+)\.", key)
        block = int(found.group(1)) if found else 0
        return block == 18 or (block > 0 and first[block][0] > last_stage)

    def identity(backbone: nn.Module) -> None:
        conv, bn = backbone.layer1[0].conv[0], backbone.layer1[0].conv[1]
        with torch.no_grad():
            conv.weight.copy_(torch.eye(conv.out_channels).view_as(conv.weight))
            bn.weight.fill_(1.0)
            bn.bias.zero_()
            bn.running_mean.zero_()
            bn.running_var.fill_(1.0 - bn.eps)  # 1 / sqrt(var + eps) == 1 exactly

    return Layout("tonylins", rename=rename, drop=dropped, initialise=lambda key: key.startswith("layer1.0.conv.0.")
                  or key.startswith("layer1.0.conv.1."), init=identity)


class PysotMobileNetV2(Backbone):
    """pysot's ``mobile_v2.MobileNetV2`` (see the module docstring), maps ``layer1`` … ``layer7``.

    Args:
        width: pysot's ``width_mult`` (1.4 in its SiamRPN++; the offline ImageNet weights are 1.0).
        last_layer: Index of the last stage built (pysot's ``used_layers`` maximum, 7).
        pretrained: Weights in pysot's layout, or ImageNet MobileNetV2 in tonylins'
            layout at width 1.0 (``mobilenet_v2``), or ``None``.
        bn_eval: BatchNorm always in eval mode.
        imagenet_input: Normalise the BGR 0–255 input for ImageNet weights (pysot feeds raw pixels: false).
    """

    def __init__(self, width: float = 1.4, last_layer: int = 7, pretrained: str | None = None, bn_eval: bool = True,
                 imagenet_input: bool = False):
        super().__init__()
        if not 1 <= int(last_layer) <= 7:
            raise ValueError(f"PysotMobileNetV2 last_layer={last_layer} must be 1 … 7")
        if not width > 0:
            raise ValueError(f"PysotMobileNetV2 width must be positive, got {width}")
        norm = EvalBatchNorm2d if bn_eval else nn.BatchNorm2d
        self.input = ImageNetInput() if imagenet_input else nn.Identity()
        channels = int(32 * width)
        self.layer0 = nn.Sequential(nn.Conv2d(3, channels, 3, 2, 0, bias=False), norm(channels), nn.ReLU6(inplace=True))
        self.feature_info = []
        last_dilation = 1
        for stage, (t, c, n, s, d) in enumerate(_PYSOT_STAGES[:last_layer], start=1):
            out = int(c * width)
            blocks = []
            for i in range(n):
                dilation = d if (i or d == last_dilation) else max(d // 2, 1)
                blocks.append(_InvertedResidual(channels, out, s if i == 0 else 1, t, dilation, norm))
                channels = out
            last_dilation = d
            setattr(self, f"layer{stage}", nn.Sequential(*blocks))
            self.feature_info.append(FeatureInfo(f"layer{stage}", out, 2 if stage == 1 else (4 if stage == 2 else 8)))
        self.pretrained: PretrainedWeights | None = None
        if pretrained:
            cut = tuple(f"layer{k}." for k in range(int(last_layer) + 1, 8))
            self.pretrained = load_pretrained(self, pretrained, [_pysot_layout(cut), _tonylins_into_pysot(last_layer)],
                                              strip=("backbone.",))

    def forward_intermediates(self, x: torch.Tensor, layers: tuple[str, ...]) -> dict[str, torch.Tensor]:
        return self.run_stages(self.layer0(self.input(x)), [f.name for f in self.feature_info], layers)
