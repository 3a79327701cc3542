"""Region-proposal heads for Siamese trackers: up-channel (SiamRPN) and depth-wise (SiamRPN++).

Both heads split into a template part (exemplar features → classification and
regression kernels, run once per target) and a search part (search features +
kernels → ``cls`` ``[B, 2k, R, R]`` and ``loc`` ``[B, 4k, R, R]``), which is
also the ONNX export split. Output channels follow the anchor order of
:mod:`siamtrack.targets.anchors`: ``cls`` channel ``c · k + a`` (c = 0
background, 1 foreground), ``loc`` channel ``j · k + a`` (j over dx, dy, dw, dh).

Kernels from one exemplar (batch 1) are shared by every search crop; in
training each pair has its own (batch ``B``), handled with a grouped
convolution. Reshapes, not views, because channels_last tensors are not viewable.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from siamtrack.models.registry import register_part

__all__ = ["xcorr_up", "xcorr_depthwise", "init_output_layer", "UpChannelRPN", "DepthwiseXCorr", "DepthwiseRPN",
           "MultiRPN"]


def _check_batch(kernel: torch.Tensor, features: torch.Tensor) -> None:
    if kernel.shape[0] not in (1, features.shape[0]):
        raise ValueError(f"kernel batch {kernel.shape[0]} must be 1 or match the search batch {features.shape[0]}")


def xcorr_up(kernel: torch.Tensor, features: torch.Tensor, out_channels: int) -> torch.Tensor:
    """Cross-correlate search features with ``out_channels`` full-depth kernels per pair.

    Args:
        kernel: ``[Bk, O · C, h, w]`` (``Bk`` 1 or ``B``); kernel ``o`` of a pair
            is channels ``o · C … (o + 1) · C − 1``.
        features: ``[B, C, H, W]``.
        out_channels: ``O``.

    Returns:
        ``[B, O, H − h + 1, W − w + 1]``.
    """
    _check_batch(kernel, features)
    b, c, h, w = features.shape
    kb, _, kh, kw = kernel.shape
    weight = kernel.reshape(kb * out_channels, c, kh, kw)
    if kb == 1:
        return F.conv2d(features, weight)
    out = F.conv2d(features.reshape(1, b * c, h, w), weight, groups=b)
    return out.reshape(b, out_channels, out.shape[-2], out.shape[-1])


def xcorr_depthwise(kernel: torch.Tensor, features: torch.Tensor) -> torch.Tensor:
    """Channel-by-channel cross-correlation (SiamRPN++).

    Args:
        kernel: ``[Bk, C, h, w]`` (``Bk`` 1 or ``B``).
        features: ``[B, C, H, W]``.

    Returns:
        ``[B, C, H − h + 1, W − w + 1]``.
    """
    _check_batch(kernel, features)
    b, c, h, w = features.shape
    if kernel.shape[0] == 1:
        # A transpose, not a reshape: the ONNX exporter must see the grouped kernel's shape statically.
        return F.conv2d(features, kernel.transpose(0, 1), groups=c)
    out = F.conv2d(features.reshape(1, b * c, h, w), kernel.reshape(b * c, 1, *kernel.shape[2:]), groups=b * c)
    return out.reshape(b, c, out.shape[-2], out.shape[-1])


def init_output_layer(conv: nn.Conv2d, std: float = 0.01) -> None:
    """Start a regression output near zero (every box = its anchor), as detection heads do.

    With the default initialisation the first ``loc`` values are of unit scale,
    i.e. random boxes up to ``e`` times their anchor: the smooth-L1 loss starts
    near 1.4 instead of the ~0.3 of predicting the anchor, and the first ~100
    steps go into undoing that (measured on the synthetic generator).
    """
    nn.init.normal_(conv.weight, std=std)
    nn.init.zeros_(conv.bias)


@register_part
class UpChannelRPN(nn.Module):
    """SiamRPN's head: template convs raise the channels to ``2k·C'`` and ``4k·C'`` kernels.

    Template: 3×3 convs ``C → 2k·C'`` (cls) and ``C → 4k·C'`` (loc) give
    ``h − 2`` sided kernels (4×4 for AlexNet's 6×6); search: 3×3 convs
    ``C → C'`` (20×20 for 22×22); cross-correlation gives ``[B, 2k, 17, 17]``
    and ``[B, 4k, 17, 17]`` (eqs. 9–10), the latter refined by a 1×1 conv.

    Args:
        in_channels: ``C``, the backbone's output channels.
        num_anchors: ``k``.
        hidden: ``C'`` (default ``C``; 256 in SiamRPN).
        out_scale: Fixed factor on both correlations. Each output sums
            ``C'·h·w`` products, so unscaled logits start in the tens (measured:
            std ≈ 12 and 15 for AlexNet widths 0.25 and 0.5) and saturate the softmax.
            ``None`` uses ``1 / sqrt(16 · C')`` (16 = the 4×4 AlexNet kernel),
            which starts them near unit scale, as SiamFC's 0.001 does for its head.
    """

    def __init__(self, in_channels: int, num_anchors: int = 5, hidden: int | None = None,
                 out_scale: float | None = None):
        super().__init__()
        hidden = hidden or in_channels
        self.in_channels, self.num_anchors, self.hidden = in_channels, num_anchors, hidden
        self.out_scale = out_scale if out_scale is not None else (hidden * 16) ** -0.5
        self.template_cls = nn.Conv2d(in_channels, hidden * 2 * num_anchors, 3)
        self.template_loc = nn.Conv2d(in_channels, hidden * 4 * num_anchors, 3)
        self.search_cls = nn.Conv2d(in_channels, hidden, 3)
        self.search_loc = nn.Conv2d(in_channels, hidden, 3)
        self.loc_adjust = nn.Conv2d(4 * num_anchors, 4 * num_anchors, 1)
        init_output_layer(self.loc_adjust)

    def template(self, z: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``[B, C, h, h]`` exemplar features → ``([B, 2k·C', h−2, h−2], [B, 4k·C', h−2, h−2])`` kernels."""
        return self.template_cls(z), self.template_loc(z)

    def search(self, x: torch.Tensor, cls_kernel: torch.Tensor,
               loc_kernel: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``[B, C, H, H]`` search features + kernels → ``([B, 2k, R, R], [B, 4k, R, R])``."""
        k = self.num_anchors
        cls = xcorr_up(cls_kernel, self.search_cls(x), 2 * k) * self.out_scale
        loc = xcorr_up(loc_kernel, self.search_loc(x), 4 * k) * self.out_scale
        return cls, self.loc_adjust(loc)


class DepthwiseXCorr(nn.Module):
    """One SiamRPN++ branch: 3×3 conv+BN+ReLU on both inputs, depth-wise xcorr, 1×1 head.

    Args:
        in_channels: Backbone channels ``C``.
        hidden: Channels of the correlated features.
        out_channels: ``2k`` (cls) or ``4k`` (loc).
    """

    def __init__(self, in_channels: int, hidden: int, out_channels: int):
        super().__init__()

        def adjust() -> nn.Sequential:
            return nn.Sequential(nn.Conv2d(in_channels, hidden, 3, bias=False), nn.BatchNorm2d(hidden),
                                 nn.ReLU(inplace=True))

        self.conv_kernel = adjust()
        self.conv_search = adjust()
        self.head = nn.Sequential(nn.Conv2d(hidden, hidden, 1, bias=False), nn.BatchNorm2d(hidden),
                                  nn.ReLU(inplace=True), nn.Conv2d(hidden, out_channels, 1))

    def forward(self, kernel: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
        """``[Bk, hidden, h, h]`` kernel (from :attr:`conv_kernel`) and ``[B, C, H, H]`` features → ``[B, out, R, R]``."""
        return self.head(xcorr_depthwise(kernel, self.conv_search(x)))


@register_part
class DepthwiseRPN(nn.Module):
    """SiamRPN++'s depth-wise correlation head (one :class:`DepthwiseXCorr` per output).

    Args:
        in_channels: ``C``, the backbone's output channels.
        num_anchors: ``k``.
        hidden: Correlated channels (default ``C``; 256 in SiamRPN++).
    """

    def __init__(self, in_channels: int, num_anchors: int = 5, hidden: int | None = None):
        super().__init__()
        hidden = hidden or in_channels
        self.in_channels, self.num_anchors, self.hidden = in_channels, num_anchors, hidden
        self.cls = DepthwiseXCorr(in_channels, hidden, 2 * num_anchors)
        self.loc = DepthwiseXCorr(in_channels, hidden, 4 * num_anchors)
        init_output_layer(self.loc.head[-1])

    def template(self, z: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``[B, C, h, h]`` exemplar features → two ``[B, hidden, h−2, h−2]`` kernels."""
        return self.cls.conv_kernel(z), self.loc.conv_kernel(z)

    def search(self, x: torch.Tensor, cls_kernel: torch.Tensor,
               loc_kernel: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``[B, C, H, H]`` search features + kernels → ``([B, 2k, R, R], [B, 4k, R, R])``."""
        return self.cls(cls_kernel, x), self.loc(loc_kernel, x)


@register_part
class MultiRPN(nn.Module):
    """SiamRPN++'s multi-layer aggregation: one :class:`DepthwiseRPN` per feature level, outputs averaged.

    pysot's ``MultiRPN``: level ``l`` gives ``(cls_l, loc_l)``; the outputs are
    ``Σ_l w_l · cls_l`` and ``Σ_l v_l · loc_l`` with ``w = softmax(cls_weight)``,
    ``v = softmax(loc_weight)`` (learned, ``weighted``) or ``1 / L`` each.

    The template part returns the kernels of every level in one flat tuple
    ``(cls_0, loc_0, cls_1, loc_1, …)``, which the search part takes back.

    Args:
        in_channels: Channels per level, e.g. ``[256, 256, 256]`` after the adjust neck.
        num_anchors: ``k``.
        hidden: Correlated channels of every level (default: the level's own, as pysot).
        weighted: Learned softmax weights (pysot's r50 config) instead of the plain mean.
    """

    def __init__(self, in_channels: list[int], num_anchors: int = 5, hidden: int | None = None,
                 weighted: bool = False):
        super().__init__()
        self.in_channels, self.num_anchors = list(in_channels), num_anchors
        self.levels = nn.ModuleList(DepthwiseRPN(c, num_anchors, hidden or c) for c in self.in_channels)
        self.weighted = weighted
        if weighted:
            self.cls_weight = nn.Parameter(torch.ones(len(self.in_channels)))
            self.loc_weight = nn.Parameter(torch.ones(len(self.in_channels)))

    def template(self, z: list[torch.Tensor]) -> tuple[torch.Tensor, ...]:
        """``L`` exemplar maps → ``2L`` kernels ``(cls_0, loc_0, …)``."""
        return tuple(kernel for level, z_l in zip(self.levels, z) for kernel in level.template(z_l))

    def search(self, x: list[torch.Tensor], *kernels: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``L`` search maps + ``2L`` kernels → ``([B, 2k, R, R], [B, 4k, R, R])``, averaged over the levels."""
        outs = [level.search(x_l, kernels[2 * i], kernels[2 * i + 1]) for i, (level, x_l) in
                enumerate(zip(self.levels, x))]
        n = len(outs)
        if self.weighted:
            w, v = F.softmax(self.cls_weight, 0), F.softmax(self.loc_weight, 0)
        else:
            w = v = torch.full((n,), 1.0 / n, device=outs[0][0].device)
        cls = sum(w[i] * outs[i][0] for i in range(n))
        loc = sum(v[i] * outs[i][1] for i in range(n))
        return cls, loc
