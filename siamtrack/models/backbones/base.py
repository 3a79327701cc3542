"""The feature contract every backbone follows."""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn


@dataclass(frozen=True)
class FeatureInfo:
    """One feature map a backbone can return.

    Attributes:
        name: Layer name accepted by :meth:`Backbone.forward_intermediates`.
        channels: Channels of that map.
        stride: Total stride in input pixels.
    """

    name: str
    channels: int
    stride: int


class Backbone(nn.Module):
    """Base class: a fully convolutional embedding with known geometry.

    Subclasses set ``feature_info`` (the last entry is the output of
    :meth:`forward`), and implement :meth:`forward_intermediates` and
    :meth:`feature_size`.
    """

    feature_info: list[FeatureInfo]

    @property
    def out_channels(self) -> int:
        """Channels of the final feature map."""
        return self.feature_info[-1].channels

    @property
    def total_stride(self) -> int:
        """Stride of the final feature map in input pixels."""
        return self.feature_info[-1].stride

    def feature_size(self, input_size: int, layer: str | None = None) -> int:
        """Spatial side of feature map ``layer`` (default: the output) for a square input."""
        raise NotImplementedError

    def forward_intermediates(self, x: torch.Tensor, layers: tuple[str, ...]) -> dict[str, torch.Tensor]:
        """Run the network and return the named feature maps.

        Args:
            x: ``[B, 3, H, W]`` images.
            layers: Names from ``feature_info``.

        Returns:
            ``{name: [B, C_name, H_name, W_name]}``.
        """
        raise NotImplementedError

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """``[B, 3, H, W]`` → ``[B, out_channels, h, w]``."""
        name = self.feature_info[-1].name
        return self.forward_intermediates(x, (name,))[name]
