"""ALTO's patch discriminator D (thesis §3.4, Table 3.2)."""

from __future__ import annotations

from typing import Sequence

import torch
from torch import nn

from siamtrack.models.backbones.alexnet import _even


class PatchDiscriminator(nn.Module):
    """Tells a real target patch from the generator's crop: one logit per patch.

    Layers (Table 3.2): four 3×3 convs with 64 (stride 2), 128 (stride 2),
    256 and 512 channels, each followed by BatchNorm and LeakyReLU, then a
    3×3 conv to one channel whose map is averaged into the logit. Padding 1
    keeps every layer's border honest for any patch side; a 127 patch gives a
    32×32 map before pooling.

    The input is raw pixels in ``[0, input_range]`` (the project's SiamFC
    convention, BGR 0..255); they are mapped to ``[-1, 1]`` by a fixed affine
    step inside :meth:`forward`, which is a constant, not state.

    Args:
        width: Channel multiplier on ``channels`` (small values for tests and
            CPU budgets).
        channels: Output channels of the four hidden convs at ``width=1``.
        strides: Their strides.
        negative_slope: LeakyReLU slope.
        input_range: Pixel value that maps to +1.
        in_channels: Channels of the input patch.
    """

    def __init__(self, width: float = 1.0, channels: Sequence[int] = (64, 128, 256, 512),
                 strides: Sequence[int] = (2, 2, 1, 1), negative_slope: float = 0.2, input_range: float = 255.0,
                 in_channels: int = 3):
        super().__init__()
        if len(channels) != len(strides):
            raise ValueError(f"channels {list(channels)} and strides {list(strides)} must have the same length")
        self.input_range = float(input_range)
        layers: list[nn.Module] = []
        prev = in_channels
        for c, s in zip(channels, strides):
            c = _even(c * width)
            # No conv bias before BN: BN's shift makes it redundant.
            layers += [nn.Conv2d(prev, c, 3, s, padding=1, bias=False), nn.BatchNorm2d(c),
                       nn.LeakyReLU(negative_slope, inplace=True)]
            prev = c
        self.features = nn.Sequential(*layers)
        self.classifier = nn.Conv2d(prev, 1, 3, 1, padding=1)

    def forward(self, patches: torch.Tensor) -> torch.Tensor:
        """``[B, C, P, P]`` patches in ``[0, input_range]`` → ``[B]`` logits (``D = sigmoid(logit)``)."""
        x = patches * (2.0 / self.input_range) - 1.0
        return self.classifier(self.features(x)).mean(dim=(1, 2, 3))
