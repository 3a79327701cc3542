"""Correlation heads that turn exemplar and search features into response maps."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn


def xcorr(kernel: torch.Tensor, features: torch.Tensor) -> torch.Tensor:
    """Cross-correlate each search feature map with its exemplar kernel.

    Args:
        kernel: ``[Bk, C, h, w]`` exemplar features; ``Bk`` is 1 (one kernel
            shared by every search crop, as in tracking with a scale pyramid) or
            ``B``.
        features: ``[B, C, H, W]`` search features.

    Returns:
        ``[B, 1, H - h + 1, W - w + 1]`` responses.
    """
    if kernel.shape[0] == 1:
        return F.conv2d(features, kernel)
    b, c, h, w = features.shape
    if kernel.shape[0] != b:
        raise ValueError(f"kernel batch {kernel.shape[0]} must be 1 or match the search batch {b}")
    # One group per pair; reshape (not view) because channels_last tensors are not viewable.
    out = F.conv2d(features.reshape(1, b * c, h, w), kernel, groups=b)
    return out.reshape(b, 1, out.shape[-2], out.shape[-1])


class XCorr(nn.Module):
    """SiamFC head: ``F(z, x) = out_scale · (θ(z) ⋆ θ(x)) + b``.

    Args:
        out_scale: Fixed factor keeping initial logits small (SiamFC 0.001;
            SiamDW uses 0.1 on 512-channel features).
        learn_bias: Whether ``b`` is a learned scalar (else 0).
    """

    def __init__(self, out_scale: float = 0.001, learn_bias: bool = True):
        super().__init__()
        self.out_scale = out_scale
        self.bias = nn.Parameter(torch.zeros(1)) if learn_bias else None

    def forward(self, kernel: torch.Tensor, features: torch.Tensor) -> torch.Tensor:
        """See :func:`xcorr`; returns ``[B, 1, R, R]`` logits."""
        out = xcorr(kernel, features) * self.out_scale
        return out + self.bias if self.bias is not None else out
