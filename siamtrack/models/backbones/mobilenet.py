"""torchvision's MobileNetV2 as a tracking backbone: ImageNet weights, stride 8, the feature maps heads take."""

from __future__ import annotations

import re

import torch
from torch import nn

from siamtrack.models.backbones.base import Backbone, FeatureInfo
from siamtrack.models.backbones.layers import EvalBatchNorm2d, ImageNetInput
from siamtrack.models.pretrained import Layout, PretrainedWeights, load_pretrained
from siamtrack.torchvision_loader import load_torchvision

__all__ = ["MobileNetV2", "tonylins_layout", "torchvision_layout"]

#: torchvision's inverted-residual settings (t, c, n, s): the stage of each ``features`` block.
_STAGES = ((1, 16, 1, 1), (6, 24, 2, 2), (6, 32, 3, 2), (6, 64, 4, 2), (6, 96, 3, 1), (6, 160, 3, 2), (6, 320, 1, 1))
#: Last block of each stage (``features`` indices): 1, 3, 6, 10, 13, 16, 17.
STAGE_ENDS = tuple(sum(n for _, _, n, _ in _STAGES[:i + 1]) for i in range(len(_STAGES)))


def torchvision_layout(last_block: int) -> Layout:
    """torchvision's own keys (``features.N...``); blocks after ``last_block`` and the classifier are dropped."""
    def cut(key: str) -> bool:
        found = re.match(r"features\.(\d+)\.", key)
        return key.startswith("classifier.") or (found is not None and int(found.group(1)) > last_block)

    return Layout("torchvision", rename=lambda key: key, drop=cut)


def tonylins_layout(last_block: int) -> Layout:
    """tonylins/pytorch-mobilenet-v2's keys (the ``mobilenet_v2`` offline file) → torchvision's.

    Both define the same network; tonylins writes each block's ``conv`` as one
    flat ``Sequential`` (conv, BN, ReLU6, conv, BN, ...) where torchvision nests
    ``Conv2dNormActivation`` modules. Per block: with expansion (t = 6)
    ``0, 1 | 3, 4 | 6, 7`` → ``0.0, 0.1 | 1.0, 1.1 | 2, 3``; without (block 1,
    t = 1) ``0, 1 | 3, 4`` → ``0.0, 0.1 | 1, 2``. The stem ``features.0`` and
    the last 1×1 conv ``features.18`` have the same names in both.
    """
    expanded = {"0": "0.0", "1": "0.1", "3": "1.0", "4": "1.1", "6": "2", "7": "3"}
    plain = {"0": "0.0", "1": "0.1", "3": "1", "4": "2"}

    def rename(key: str) -> str | None:
        found = re.fullmatch(r"features\.(\d+)\.conv\.(\d+)\.(.+)", key)
        if found is None:
            return key if re.fullmatch(r"features\.(0|18)\.[01]\..+", key) else None
        block, index, leaf = found.groups()
        table = plain if block == "1" else expanded
        return f"features.{block}.conv.{table[index]}.{leaf}" if index in table else None

    return Layout("tonylins", rename=rename, drop=torchvision_layout(last_block).drop)


class MobileNetV2(Backbone):
    """``torchvision.models.mobilenet_v2``'s ``features``, cut after block ``last_block``.

    The modules are torchvision's own (its constructor builds them), so its
    ImageNet weights load by key; the offline ``mobilenet_v2`` weights load
    through :func:`tonylins_layout`. The input is siamtrack's raw BGR 0–255
    crop, normalised inside the graph (:class:`ImageNetInput`).

    Stride: torchvision's network reaches stride 32. With ``dilate`` the
    blocks after stride 8 keep stride 1 and dilate their depth-wise 3×3 convs
    instead, as pysot does (stage 4: 1 then 2, stage 5: 2, stage 6: 2 then 4,
    stage 7: 4; padding = dilation), so every published map has stride 8.

    Published maps (``feature_info``): the stage ends up to ``last_block``,
    named ``features.<block>``: ``features.3`` (24 ch at width 1, stride 4),
    ``features.6`` (32, stride 8), ``features.10`` (64), ``features.13`` (96),
    ``features.16`` (160), ``features.17`` (320); :meth:`forward` returns the
    last. Cut after block 6 (the default) the network is pysot's stride-8
    MobileNetV2 trunk without any dilation.

    Args:
        width: torchvision's ``width_mult`` (ImageNet weights exist for 1.0).
        last_block: Index of the last ``features`` block kept; must end a stage.
        dilate: Keep stride 8 after block 6 by dilation (else torchvision's strides).
        pretrained: Weights source (see :mod:`siamtrack.models.pretrained`), or ``None`` for random weights.
        bn_eval: BatchNorm always in eval mode (:class:`EvalBatchNorm2d`): ImageNet statistics, never updated.
        imagenet_input: Normalise the BGR 0–255 input as torchvision's weights expect.
    """

    def __init__(self, width: float = 1.0, last_block: int = 6, dilate: bool = True, pretrained: str | None = None,
                 bn_eval: bool = True, imagenet_input: bool = True):
        super().__init__()
        mobilenet_v2 = load_torchvision("the MobileNetV2 backbone").models.mobilenet_v2
        if last_block not in STAGE_ENDS:
            raise ValueError(f"MobileNetV2 last_block={last_block} must end a stage: one of {list(STAGE_ENDS)}")
        if not width > 0:
            raise ValueError(f"MobileNetV2 width must be positive, got {width}")
        net = mobilenet_v2(weights=None, width_mult=width, norm_layer=EvalBatchNorm2d if bn_eval else None)
        self.input = ImageNetInput() if imagenet_input else nn.Identity()
        self.features = net.features[:last_block + 1]
        self.last_block = last_block
        if dilate:
            self._dilate()
        self.feature_info = []
        stride = 2
        for i, (_, c, n, s) in enumerate(_STAGES):
            if not dilate or stride < 8:
                stride *= s
            if STAGE_ENDS[i] > last_block:
                break
            if STAGE_ENDS[i] >= 3:
                channels = self.features[STAGE_ENDS[i]].out_channels
                self.feature_info.append(FeatureInfo(f"features.{STAGE_ENDS[i]}", channels, stride))
        self.pretrained: PretrainedWeights | None = None
        if pretrained:
            self.pretrained = load_pretrained(self, pretrained,
                                              [torchvision_layout(last_block), tonylins_layout(last_block)])

    def _dilate(self) -> None:
        """Blocks 7 … 17: stride 1, depth-wise convs dilated (pysot's schedule, see the class docstring)."""
        dilation = {7: 1, 8: 2, 9: 2, 10: 2, 11: 2, 12: 2, 13: 2, 14: 2, 15: 4, 16: 4, 17: 4}
        for index, block in enumerate(self.features):
            if index not in dilation:
                continue
            depthwise = block.conv[1][0]  # t = 6 blocks: conv[0] expands, conv[1] is the 3×3 depth-wise
            d = dilation[index]
            depthwise.stride, depthwise.dilation, depthwise.padding = (1, 1), (d, d), (d, d)

    def forward_intermediates(self, x: torch.Tensor, layers: tuple[str, ...]) -> dict[str, torch.Tensor]:
        return self.run_stages(self.input(x), [f"features.{i}" for i in range(len(self.features))], layers)
