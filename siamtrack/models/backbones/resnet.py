"""torchvision's ResNets as tracking backbones: ImageNet weights, stride 8 by dilation, layers 1–4."""

from __future__ import annotations

import re

import torch
from torch import nn

from siamtrack.models.backbones.base import Backbone, FeatureInfo
from siamtrack.models.backbones.layers import EvalBatchNorm2d, ImageNetInput
from siamtrack.models.pretrained import Layout, PretrainedWeights, load_pretrained
from siamtrack.torchvision_loader import load_torchvision

__all__ = ["ResNet"]

_LAYERS = ("layer1", "layer2", "layer3", "layer4")


class ResNet(Backbone):
    """``torchvision.models.resnet18/34/50``'s trunk up to ``last_layer``, for Siamese trackers.

    Built by torchvision's constructor (same modules and keys, so its ImageNet
    weights load as they are). With ``dilate`` (bottleneck ResNets only:
    torchvision's basic block has no dilation) layer3 and layer4 replace their
    stride by dilation 2 and 4 (torchvision's ``replace_stride_with_dilation``,
    as pysot's SiamRPN++ does), so layers 2–4 all have stride 8 and can be
    correlated and averaged (multi-layer aggregation). The input is siamtrack's
    raw BGR 0–255 crop, normalised inside the graph.

    Published maps: ``layer1`` (stride 4) … ``last_layer``; channels 64/128/256/512
    (ResNet-18/34) or 256/512/1024/2048 (ResNet-50), times ``width``.

    Args:
        depth: 18, 34 or 50.
        last_layer: ``layer1`` … ``layer4``; later layers are not built.
        dilate: Stride 8 for layer3/4 by dilation (ResNet-50 only).
        width: Channel multiplier of the bottleneck widths (torchvision's
            ``width_per_group`` is scaled; ImageNet weights exist for 1.0 only).
        pretrained: Weights source (see :mod:`siamtrack.models.pretrained`), or ``None``.
        bn_eval: BatchNorm always in eval mode (:class:`EvalBatchNorm2d`).
        imagenet_input: Normalise the BGR 0–255 input as torchvision's weights expect.
    """

    def __init__(self, depth: int = 50, last_layer: str = "layer4", dilate: bool = True, width: float = 1.0,
                 pretrained: str | None = None, bn_eval: bool = True, imagenet_input: bool = True):
        super().__init__()
        resnet = load_torchvision("the ResNet backbone").models.resnet
        builders = {18: resnet.resnet18, 34: resnet.resnet34, 50: resnet.resnet50}
        if depth not in builders:
            raise ValueError(f"ResNet depth={depth}: torchvision builds 18, 34 or 50 here")
        if last_layer not in _LAYERS:
            raise ValueError(f"ResNet last_layer={last_layer!r} must be one of {list(_LAYERS)}")
        if dilate and depth != 50:
            raise ValueError(f"ResNet-{depth} has basic blocks, which torchvision cannot dilate: use dilate=false "
                             "(stride 16/32 after layer2) or depth=50")
        kwargs = {"norm_layer": EvalBatchNorm2d if bn_eval else None,
                  "replace_stride_with_dilation": [False, dilate, dilate]}
        if width != 1.0:
            if depth != 50 or not width > 0:
                raise ValueError(f"ResNet width={width}: only ResNet-50 takes a width (its bottleneck groups)")
            kwargs["width_per_group"] = max(1, int(round(64 * width)))
        net = builders[depth](weights=None, **{k: v for k, v in kwargs.items() if v is not None})
        self.input = ImageNetInput() if imagenet_input else nn.Identity()
        self.conv1, self.bn1, self.relu, self.maxpool = net.conv1, net.bn1, net.relu, net.maxpool
        keep = _LAYERS[:_LAYERS.index(last_layer) + 1]
        for name in keep:
            setattr(self, name, getattr(net, name))
        stride = 4
        self.feature_info = []
        for i, name in enumerate(keep):
            if i and not (dilate and i >= 2):
                stride *= 2
            block = getattr(self, name)[-1]
            channels = (block.conv3 if hasattr(block, "conv3") else block.conv2).out_channels
            self.feature_info.append(FeatureInfo(name, channels, stride))
        self.pretrained: PretrainedWeights | None = None
        if pretrained:
            self.pretrained = load_pretrained(self, pretrained, [_torchvision_layout(keep)])

    def forward_intermediates(self, x: torch.Tensor, layers: tuple[str, ...]) -> dict[str, torch.Tensor]:
        x = self.maxpool(self.relu(self.bn1(self.conv1(self.input(x)))))
        return self.run_stages(x, [f.name for f in self.feature_info], layers)


def _torchvision_layout(keep: tuple[str, ...]) -> Layout:
    """torchvision's keys; the layers not kept and the classifier (``fc``) are dropped."""
    def cut(key: str) -> bool:
        found = re.match(r"(layer\d)\.", key)
        return key.startswith("fc.") or (found is not None and found.group(1) not in keep)

    return Layout("torchvision", rename=lambda key: key, drop=cut)
