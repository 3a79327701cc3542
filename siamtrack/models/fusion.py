"""Coarse-fine fusion (ALTO thesis §3.2.2, eq. 3.8).

One backbone, two depths: a *shallow* intermediate embedding at stride 4
(more spatial detail, less semantics) and the *deep* final one at stride 8.
Each pair of embeddings is cross-correlated by its own head, giving for
AlexNet with 127/255 crops a 33×33 shallow map and a 17×17 deep map. Both
are trained with their own labels and fused inside the search graph. (The
names say which layer, not which map is "coarse", a word that reads both
ways here: coarse features come with a fine grid.)

Grid alignment. Response cell ``u`` of an ``R × R`` map at stride ``k`` sits at
search-crop point ``S/2 + (u − (R − 1)/2) · k`` (see
:mod:`siamtrack.targets.score_maps`), so both grids are centred on the crop
centre and, for symmetric crops, span the same extent:
``(R_4 − 1) · 4 = (R_8 − 1) · 8`` (32 · 4 = 16 · 8 for 127/255). The fused
map therefore lives on the stride-4 grid: the stride-8 map is resampled onto
it by bilinear interpolation with ``align_corners=True``, which puts deep
cell ``j`` exactly on shallow cell ``2j`` and interpolates the cells in
between. The fused response has ``total_stride`` 4 and side ``R_4``; the
runtime maps its peak back with exactly those two numbers from the bundle.
"""

from __future__ import annotations

from typing import Sequence

import torch
import torch.nn.functional as F
from torch import nn

from siamtrack.models.backbones.base import Backbone
from siamtrack.models.registry import register_part


def resample_to_grid(response: torch.Tensor, size: int, stride: int, target_stride: int) -> torch.Tensor:
    """Resample a centred response map onto a denser centred grid covering the same crop extent.

    Args:
        response: ``[B, 1, r, r]`` map at ``stride``.
        size: Side ``R`` of the target grid.
        stride: Stride of ``response`` in crop pixels.
        target_stride: Stride of the target grid.

    Returns:
        ``[B, 1, R, R]``; cell ``j`` of ``response`` lands on target cell
        ``j · stride / target_stride``, cells in between are bilinear.

    Raises:
        ValueError: if the two grids do not span the same extent,
            ``(r − 1) · stride != (R − 1) · target_stride``.
    """
    r = response.shape[-1]
    if (r - 1) * stride != (size - 1) * target_stride:
        raise ValueError(f"a {r}x{r} map at stride {stride} and a {size}x{size} grid at stride {target_stride} "
                         "do not cover the same crop extent; their cells cannot be aligned")
    return F.interpolate(response, size=(size, size), mode="bilinear", align_corners=True)


@register_part
class SiamFusion(nn.Module):
    """Siamese net with a shallow (stride 4) and a deep (stride 8) response, fused in the graph.

    Args:
        backbone: Shared embedding publishing both layers in ``feature_info``.
        shallow_head: ``head(kernel, features) -> [B, 1, R_s, R_s]`` on the
            intermediate embeddings.
        deep_head: The same on the final embeddings.
        layers: ``(intermediate, final)`` feature names; default the backbone's
            last two ``feature_info`` entries (AlexNet: conv2, conv5; CIResNet:
            layer1, layer2).
        weights: ``(w_shallow, w_deep)`` fusion weights on the two logit maps.

    Raises:
        ValueError: for unknown layers, or a deep stride that is not a
            multiple > 1 of the shallow one.
    """

    def __init__(self, backbone: Backbone, shallow_head: nn.Module, deep_head: nn.Module,
                 layers: Sequence[str] | None = None, weights: Sequence[float] = (0.5, 0.5)):
        super().__init__()
        self.backbone = backbone
        self.shallow_head = shallow_head
        self.deep_head = deep_head
        info = {f.name: f for f in backbone.feature_info}
        self.layers = tuple(layers) if layers is not None else tuple(f.name for f in backbone.feature_info[-2:])
        if len(self.layers) != 2 or any(n not in info for n in self.layers):
            raise ValueError(f"layers must name two of {list(info)}, got {list(self.layers)}")
        self.shallow_stride, self.deep_stride = (info[n].stride for n in self.layers)
        if self.deep_stride % self.shallow_stride or self.deep_stride <= self.shallow_stride:
            raise ValueError(f"the deep stride {self.deep_stride} must be a multiple > 1 of the "
                             f"shallow stride {self.shallow_stride}")
        if len(weights) != 2:
            raise ValueError(f"weights must be (shallow, deep), got {list(weights)}")
        self.weights = tuple(float(w) for w in weights)

    @property
    def total_stride(self) -> int:
        """Stride of the fused response: the shallow layer's."""
        return self.shallow_stride

    def map_sizes(self, exemplar_size: int, search_size: int) -> tuple[int, int]:
        """Sides ``(R_s, R_d)`` of the shallow and deep maps (33, 17 for AlexNet at 127/255)."""
        return tuple(self.backbone.feature_size(search_size, n) - self.backbone.feature_size(exemplar_size, n) + 1
                     for n in self.layers)

    def response_size(self, exemplar_size: int, search_size: int) -> int:
        """Side of the fused response: the shallow map's."""
        return self.map_sizes(exemplar_size, search_size)[0]

    def template_branch(self, z: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``[B, 3, Z, Z]`` → ``(shallow kernel [B, C_s, h_s, h_s], deep kernel [B, C_d, h_d, h_d])``."""
        feats = self.backbone.forward_intermediates(z, self.layers)
        return feats[self.layers[0]], feats[self.layers[1]]

    def search_branch(self, x: torch.Tensor, kernel_shallow: torch.Tensor,
                      kernel_deep: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Both responses and their fusion on the shallow (stride-4) grid.

        Args:
            x: ``[N, 3, S, S]`` search crops.
            kernel_shallow: ``[1 or N, C_s, h_s, h_s]``.
            kernel_deep: ``[1 or N, C_d, h_d, h_d]``.

        Returns:
            ``(fused [N, 1, R_s, R_s], shallow logits [N, 1, R_s, R_s], deep logits [N, 1, R_d, R_d])``.
        """
        feats = self.backbone.forward_intermediates(x, self.layers)
        shallow = self.shallow_head(kernel_shallow, feats[self.layers[0]])
        deep = self.deep_head(kernel_deep, feats[self.layers[1]])
        deep_up = resample_to_grid(deep, shallow.shape[-1], self.deep_stride, self.shallow_stride)
        w_shallow, w_deep = self.weights
        return w_shallow * shallow + w_deep * deep_up, shallow, deep

    def forward(self, z: torch.Tensor, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """``[B, 3, Z, Z]``, ``[B, 3, S, S]`` → ``(fused, shallow, deep)`` as in :meth:`search_branch`."""
        return self.search_branch(x, *self.template_branch(z))
