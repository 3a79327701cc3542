"""CIResNet: ResNet with cropping-inside-residual units (SiamDW, Zhang & Peng 2019).

Padding lets a residual unit keep its spatial size, but the outermost feature
ring then depends on the zero border rather than on the image, which biases a
Siamese network towards the crop centre. A CIR unit crops that ring away
*after* the residual addition, so every output feature depends on image
pixels only: the whole network is as translation-equivariant as an unpadded
one (AlexNet) while keeping residual connections.

The default arguments build CIResNet-22 (ALTO thesis Table 3.1): total stride
8, 512 output channels, receptive field 93, 5×5 features for a 127 exemplar
and 21×21 for a 255 search crop (17×17 response). Deeper or wider variants
are a config change (``blocks``, ``planes``, ``width``).
"""

from __future__ import annotations

from typing import Sequence

import torch
from torch import nn

from siamtrack.models.backbones.base import Backbone, FeatureInfo


def crop_border(x: torch.Tensor, pixels: int) -> torch.Tensor:
    """``[B, C, H, W]`` → ``[B, C, H − 2p, W − 2p]``: drop ``p`` pixels from every side.

    A slice, not ``.contiguous()``: that would silently turn channels_last back into NCHW.
    """
    return x[:, :, pixels:-pixels, pixels:-pixels]


class CIRBottleneck(nn.Module):
    """Bottleneck residual unit with the padded border cropped inside the residual.

    ``1×1 → 3×3 (padding 1) → 1×1`` convs with BN after each and ReLU after the
    first two; the shortcut (a 1×1 conv + BN projection when the channel count
    changes) is added, then ReLU (unless ``last_relu`` is off) and the
    outermost 1 px ring is cropped: the only features the padding touched.

    Args:
        in_channels: Input channels.
        planes: Bottleneck width; the unit outputs ``planes · expansion`` channels.
        expansion: Output channels per bottleneck channel (ResNet: 4).
        last_relu: Apply ReLU after the addition (SiamDW drops it on the very
            last unit so the embedding is not clipped at zero).
    """

    def __init__(self, in_channels: int, planes: int, expansion: int = 4, last_relu: bool = True):
        super().__init__()
        out_channels = planes * expansion
        self.body = nn.Sequential(
            nn.Conv2d(in_channels, planes, 1, bias=False), nn.BatchNorm2d(planes), nn.ReLU(inplace=True),
            nn.Conv2d(planes, planes, 3, padding=1, bias=False), nn.BatchNorm2d(planes), nn.ReLU(inplace=True),
            nn.Conv2d(planes, out_channels, 1, bias=False), nn.BatchNorm2d(out_channels),
        )
        self.shortcut = nn.Identity() if in_channels == out_channels else nn.Sequential(
            nn.Conv2d(in_channels, out_channels, 1, bias=False), nn.BatchNorm2d(out_channels))
        self.last_relu = last_relu

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """``[B, C_in, H, W]`` → ``[B, planes · expansion, H − 2, W − 2]``."""
        out = self.body(x) + self.shortcut(x)
        if self.last_relu:
            out = torch.relu(out)
        return crop_border(out, 1)


class CIResNet(Backbone):
    """Cropping-inside-residual ResNet; the defaults give CIResNet-22.

    Stem: conv 7×7/``stem_channels`` stride 2 padding 3, BN, ReLU, crop 2 px per
    side (the pixels the 3-px padding reached at stride 2), 2×2 max-pool
    stride 2 (stride 4). Then one stage per entry of ``blocks``: stage ``i`` has
    ``blocks[i]`` :class:`CIRBottleneck` units of width ``planes[i]``; every
    stage after the first down-samples by 2 with a 2×2 max-pool after its first
    (stride-1) unit, never with a strided conv, which would mis-align the
    crops. The last unit has no ReLU.

    Feature maps (``feature_info``): ``stem`` (stride 4), ``layer1`` (stride 4),
    ``layer2`` (stride 8), … ; the last one is :meth:`forward`'s output.

    Args:
        blocks: Units per stage (CIResNet-22: ``(3, 4)``).
        planes: Bottleneck width per stage (``(64, 128)``; outputs ×``expansion``).
        stem_channels: Channels of the stem conv (64).
        expansion: Bottleneck expansion (4).
        width: Multiplier on every channel count (1.0 = published); small
            values make test models cheap.
    """

    def __init__(self, blocks: Sequence[int] = (3, 4), planes: Sequence[int] = (64, 128),
                 stem_channels: int = 64, expansion: int = 4, width: float = 1.0):
        super().__init__()
        if len(blocks) != len(planes) or not blocks or min(blocks) < 1:
            raise ValueError(f"blocks {list(blocks)} and planes {list(planes)} need one positive entry per stage")
        scaled = lambda c: max(1, int(round(c * width)))  # noqa: E731
        stem = scaled(stem_channels)
        self.blocks = tuple(int(b) for b in blocks)
        self.stem = nn.Sequential(nn.Conv2d(3, stem, 7, 2, padding=3, bias=False), nn.BatchNorm2d(stem),
                                  nn.ReLU(inplace=True))
        self.stem_pool = nn.MaxPool2d(2, 2)
        self.feature_info = [FeatureInfo("stem", stem, 4)]
        stages, in_ch, stride = [], stem, 4
        for i, (n, p) in enumerate(zip(self.blocks, planes)):
            p = scaled(p)
            last_stage = i == len(self.blocks) - 1
            units: list[nn.Module] = []
            for j in range(n):
                units.append(CIRBottleneck(in_ch, p, expansion, last_relu=not (last_stage and j == n - 1)))
                in_ch = p * expansion
                if i > 0 and j == 0:
                    units.append(nn.MaxPool2d(2, 2))
            stride *= 2 if i > 0 else 1
            stages.append(nn.Sequential(*units))
            self.feature_info.append(FeatureInfo(f"layer{i + 1}", in_ch, stride))
        self.stages = nn.ModuleList(stages)
        self.reset_parameters()

    def reset_parameters(self) -> None:
        """Kaiming-normal convs (fan-out, as torchvision's ResNet and SiamDW), BN at identity."""
        for m in self.modules():
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")
            elif isinstance(m, nn.BatchNorm2d):
                nn.init.ones_(m.weight)
                nn.init.zeros_(m.bias)

    def feature_size(self, input_size: int, layer: str | None = None) -> int:
        layer = layer or self.feature_info[-1].name
        names = [f.name for f in self.feature_info]
        if layer not in names:
            raise KeyError(f"unknown layer {layer!r}; this CIResNet has {names}")
        size = (input_size + 2 * 3 - 7) // 2 + 1 - 2 * 2  # conv1 then the 2-px crop
        size = (size - 2) // 2 + 1                         # 2×2 max-pool, stride 2
        if layer == "stem":
            return size
        for i, n in enumerate(self.blocks):
            size -= 2                                      # first unit's crop
            if i > 0:
                size = (size - 2) // 2 + 1                 # the stage's max-pool
            size -= 2 * (n - 1)                            # remaining units
            if layer == f"layer{i + 1}":
                return size
        raise AssertionError("unreachable")

    def forward_intermediates(self, x: torch.Tensor, layers: tuple[str, ...]) -> dict[str, torch.Tensor]:
        names = [f.name for f in self.feature_info]
        unknown = set(layers) - set(names)
        if unknown:
            raise KeyError(f"unknown layer(s) {sorted(unknown)}; this CIResNet publishes {names}")
        deepest = max(names.index(n) for n in layers)
        out: dict[str, torch.Tensor] = {}
        x = self.stem_pool(crop_border(self.stem(x), 2))
        if "stem" in layers:
            out["stem"] = x
        for i, stage in enumerate(self.stages[:deepest]):  # stop after the deepest requested map
            x = stage(x)
            if f"layer{i + 1}" in layers:
                out[f"layer{i + 1}"] = x
        return out


#: The published configuration's name; ``CIResNet()`` builds it.
CIResNet22 = CIResNet
