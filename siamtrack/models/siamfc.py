"""SiamFC: a Siamese embedding followed by a cross-correlation head."""

from __future__ import annotations

import torch
from torch import nn

from siamtrack.models.backbones.base import Backbone


class SiamFC(nn.Module):
    """Fully-convolutional Siamese tracker ``F(z, x) = θ(z) ⋆ θ(x) + b``.

    The network holds no tracking state: the template branch returns the
    kernel and the caller passes it back to the search branch, which is also
    the ONNX export split.

    Args:
        backbone: Shared embedding θ.
        head: Module ``head(kernel, features) -> [B, 1, R, R]``.
    """

    def __init__(self, backbone: Backbone, head: nn.Module):
        super().__init__()
        self.backbone = backbone
        self.head = head

    @property
    def total_stride(self) -> int:
        """Stride of the response map in search-crop pixels."""
        return self.backbone.total_stride

    def response_size(self, exemplar_size: int, search_size: int) -> int:
        """Side of the response map for the given crop sizes (17 for 127/255 AlexNet)."""
        return self.backbone.feature_size(search_size) - self.backbone.feature_size(exemplar_size) + 1

    def template_branch(self, z: torch.Tensor) -> torch.Tensor:
        """``[B, 3, Z, Z]`` exemplars → ``[B, C, h, h]`` kernels."""
        return self.backbone(z)

    def search_branch(self, x: torch.Tensor, kernel: torch.Tensor) -> torch.Tensor:
        """``[N, 3, S, S]`` search crops and ``[1 or N, C, h, h]`` kernels → ``[N, 1, R, R]`` logits."""
        return self.head(kernel, self.backbone(x))

    def forward(self, z: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
        """``[B, 3, Z, Z]``, ``[B, 3, S, S]`` → ``[B, 1, R, R]`` response logits."""
        return self.search_branch(x, self.template_branch(z))
