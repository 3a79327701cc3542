"""SiamFC: a Siamese embedding followed by a cross-correlation head."""

from __future__ import annotations

from typing import Callable, Sequence

import torch
from torch import nn

from siamtrack.models.backbones.base import Backbone
from siamtrack.models.necks import AdjustNeck, NeckFactory, embed, make_neck, response_geometry
from siamtrack.models.registry import register_part


@register_part
class SiamFC(nn.Module):
    """Fully-convolutional Siamese tracker ``F(z, x) = θ(z) ⋆ θ(x) + b``.

    The network holds no tracking state: the template branch returns the
    kernel and the caller passes it back to the search branch, which is also
    the ONNX export split.

    With a pretrained padded backbone (MobileNetV2, ResNet) the features go
    through an :class:`~siamtrack.models.necks.AdjustNeck` (1×1 conv + BN,
    the template's map centre-cropped) first; the response geometry is then
    checked to be centred (:func:`~siamtrack.models.necks.response_geometry`).

    Args:
        backbone: Shared embedding θ.
        head: Module with ``template(features) -> kernel`` and ``head(kernel,
            features) -> [B, 1, R, R]`` (:class:`~siamtrack.models.heads.XCorr`,
            :class:`~siamtrack.models.heads.DepthwiseXCorrHead`), or a factory
            called as ``head(in_channels=...)`` with the neck's (else the
            backbone's) channels, as a Hydra ``_partial_`` node gives it.
        neck: Optional neck module or factory (``neck(in_channels=[...])``).
        layer: Backbone map to correlate (default: the backbone's output).
    """

    def __init__(self, backbone: Backbone, head: nn.Module | Callable[..., nn.Module],
                 neck: AdjustNeck | NeckFactory | None = None, layer: str | None = None):
        super().__init__()
        self.backbone = backbone
        self.layers: Sequence[str] | None = [layer] if layer is not None else None
        neck = make_neck(neck, backbone, self.layers or [backbone.feature_info[-1].name])
        if neck is not None:
            self.neck = neck
        self.head = head if isinstance(head, nn.Module) else head(
            in_channels=neck.out_channels[0] if neck is not None else backbone.info(
                layer or backbone.feature_info[-1].name).channels)

    @property
    def total_stride(self) -> int:
        """Stride of the response map in search-crop pixels."""
        return self.backbone.info(self.layers[0]).stride if self.layers else self.backbone.total_stride

    def response_size(self, exemplar_size: int, search_size: int) -> int:
        """Side of the response map for the given crop sizes (17 for 127/255 AlexNet, 25 with a 7×7 template crop)."""
        neck = getattr(self, "neck", None)
        if neck is None and self.layers is None:
            return self.backbone.feature_size(search_size) - self.backbone.feature_size(exemplar_size) + 1
        return response_geometry(self.backbone, self.layers, getattr(neck, "template_crop", None), exemplar_size,
                                 search_size)

    def _features(self, x: torch.Tensor, template: bool) -> torch.Tensor:
        return embed(self.backbone, getattr(self, "neck", None), self.layers, x, template)[0]

    def template_branch(self, z: torch.Tensor) -> torch.Tensor:
        """``[B, 3, Z, Z]`` exemplars → ``[B, C, h, h]`` kernels."""
        return self.head.template(self._features(z, template=True))

    def search_branch(self, x: torch.Tensor, kernel: torch.Tensor) -> torch.Tensor:
        """``[N, 3, S, S]`` search crops and ``[1 or N, C, h, h]`` kernels → ``[N, 1, R, R]`` logits."""
        return self.head(kernel, self._features(x, template=False))

    def forward(self, z: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
        """``[B, 3, Z, Z]``, ``[B, 3, S, S]`` → ``[B, 1, R, R]`` response logits."""
        return self.search_branch(x, self.template_branch(z))
