"""Correlation heads that turn exemplar and search features into response maps."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from siamtrack.models.registry import register_part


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


def xcorr_fft(kernel: torch.Tensor, features: torch.Tensor) -> torch.Tensor:
    """:func:`xcorr` computed with real FFTs: the same values up to fp32 rounding.

    For large kernels (e.g. 25×25 stride-4 exemplar features) the grouped
    convolution of :func:`xcorr` is slow on CPU, its backward pass above all;
    the FFT costs ``O(C·H·W·log(HW))`` whatever the kernel size. The
    correlation ``IFFT(FFT(x) · conj(FFT(k)))`` is circular, but on the valid
    ``(H − h + 1) × (W − w + 1)`` part no index wraps around. Computed in fp32.

    Args:
        kernel: ``[Bk, C, h, w]``, ``Bk`` 1 or ``B``.
        features: ``[B, C, H, W]``.

    Returns:
        ``[B, 1, H − h + 1, W − w + 1]`` float32 responses.
    """
    size = features.shape[-2:]
    h, w = kernel.shape[-2:]
    spectrum = torch.fft.rfft2(features.float(), s=size) * torch.fft.rfft2(kernel.float(), s=size).conj()
    out = torch.fft.irfft2(spectrum.sum(1, keepdim=True), s=size)
    return out[..., :size[0] - h + 1, :size[1] - w + 1]


@register_part
class XCorr(nn.Module):
    """SiamFC head: ``F(z, x) = out_scale · (θ(z) ⋆ θ(x)) + b``.

    Args:
        out_scale: Fixed factor keeping initial logits small (SiamFC 0.001;
            SiamDW uses 0.1 on 512-channel features).
        learn_bias: Whether ``b`` is a learned scalar (else 0).
        fft_in_training: Correlate with :func:`xcorr_fft` in training mode (about
            10× faster for 25×25 kernels on CPU). Eval mode, and so the exported
            graph, keeps the plain convolution, which ONNX has and which is fast
            for the one kernel shared by all scales at tracking time.
    """

    def __init__(self, out_scale: float = 0.001, learn_bias: bool = True, fft_in_training: bool = False):
        super().__init__()
        self.out_scale = out_scale
        self.bias = nn.Parameter(torch.zeros(1)) if learn_bias else None
        self.fft_in_training = fft_in_training

    def template(self, features: torch.Tensor) -> torch.Tensor:
        """Exemplar features → the kernel: the features themselves."""
        return features

    def forward(self, kernel: torch.Tensor, features: torch.Tensor) -> torch.Tensor:
        """See :func:`xcorr`; returns ``[B, 1, R, R]`` logits."""
        correlate = xcorr_fft if self.fft_in_training and self.training else xcorr
        out = correlate(kernel, features) * self.out_scale
        return out + self.bias if self.bias is not None else out


@register_part
class DepthwiseXCorrHead(nn.Module):
    """A score-map head with SiamRPN++'s depth-wise correlation: one ``[B, 1, R, R]`` logit map.

    :class:`~siamtrack.models.rpn.DepthwiseXCorr` with one output channel:
    3×3 conv + BN + ReLU on template and search features, channel-by-channel
    correlation, then 1×1 conv + BN + ReLU and a 1×1 conv to one logit. The
    3×3 convs are valid on both branches, so the response side is that of the
    plain cross-correlation of the features.

    Args:
        in_channels: Channels of the features (the neck's output).
        hidden: Channels of the correlated maps (default ``in_channels``).
    """

    def __init__(self, in_channels: int, hidden: int | None = None):
        super().__init__()
        from siamtrack.models.rpn import DepthwiseXCorr, init_output_layer

        self.in_channels = in_channels
        self.branch = DepthwiseXCorr(in_channels, hidden or in_channels, 1)
        init_output_layer(self.branch.head[-1])  # start from a flat map: the loss decides where the peak goes

    def template(self, features: torch.Tensor) -> torch.Tensor:
        """``[B, C, h, h]`` exemplar features → ``[B, hidden, h − 2, h − 2]`` kernel."""
        return self.branch.conv_kernel(features)

    def forward(self, kernel: torch.Tensor, features: torch.Tensor) -> torch.Tensor:
        """Kernel (from :meth:`template`, batch 1 or B) and ``[B, C, H, H]`` features → ``[B, 1, R, R]``."""
        return self.branch(kernel, features)
