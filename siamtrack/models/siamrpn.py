"""SiamRPN: Siamese features followed by a region-proposal head (Li et al. 2018)."""

from __future__ import annotations

from typing import Callable, Sequence

import torch
from torch import nn

from siamtrack.models.backbones.base import Backbone
from siamtrack.models.necks import AdjustNeck, NeckFactory, embed, make_neck, response_geometry
from siamtrack.models.registry import register_part
from siamtrack.targets.anchors import AnchorGenerator


@register_part
class SiamRPN(nn.Module):
    """Siamese region-proposal tracker: per-anchor foreground scores and box regressions.

    The network holds no tracking state: the template branch returns the two
    kernels and the caller passes them back to the search branch (the ONNX
    export split). Outputs follow the anchor order of
    :mod:`siamtrack.targets.anchors`.

    Args:
        backbone: Shared embedding.
        head: An RPN head (``template(z_feat)``, ``search(x_feat, cls_kernel,
            loc_kernel)``, ``num_anchors``, ``in_channels``), or a factory
            called as ``head(in_channels=backbone.out_channels,
            num_anchors=anchors.num_anchors)`` — what a Hydra ``_partial_``
            node gives, so configs never repeat channel counts.
        anchors: The anchor shapes; their stride must be the backbone's.
        neck: Optional :class:`~siamtrack.models.necks.AdjustNeck` or factory
            (``neck(in_channels=[...])``): SiamRPN++'s adjust layers and template crop.
        layers: Backbone maps to take, e.g. ``[layer2, layer3, layer4]`` with a
            :class:`~siamtrack.models.rpn.MultiRPN` head (default: the backbone's output).

    Raises:
        ValueError: if the head's channels or anchor count, or the anchors'
            stride, disagree with the other parts.
    """

    def __init__(self, backbone: Backbone, head: nn.Module | Callable[..., nn.Module], anchors: AnchorGenerator,
                 neck: AdjustNeck | NeckFactory | None = None, layers: Sequence[str] | None = None):
        super().__init__()
        self.layers = list(layers) if layers is not None else None
        names = self.layers or [backbone.feature_info[-1].name]
        neck = make_neck(neck, backbone, names)
        channels = neck.out_channels if neck is not None else [backbone.info(n).channels for n in names]
        head_channels = channels[0] if len(channels) == 1 else channels
        if not isinstance(head, nn.Module):
            head = head(in_channels=head_channels, num_anchors=anchors.num_anchors)
        if head.in_channels != head_channels:
            raise ValueError(f"head expects {head.in_channels} channels, the features give {head_channels}")
        if head.num_anchors != anchors.num_anchors:
            raise ValueError(f"head predicts {head.num_anchors} anchors per cell, the anchor set has "
                             f"{anchors.num_anchors} ({anchors})")
        strides = {backbone.info(n).stride for n in names}
        if strides != {anchors.stride}:
            raise ValueError(f"anchor stride {anchors.stride} != backbone stride {sorted(strides)}")
        self.backbone = backbone
        if neck is not None:
            self.neck = neck
        self.head = head
        self.anchors = anchors  # plain data, not a parameter or buffer: no state on the network

    @property
    def total_stride(self) -> int:
        """Stride of the score map in search-crop pixels."""
        return self.anchors.stride

    @property
    def num_anchors(self) -> int:
        """``k``: anchors per score-map cell."""
        return self.anchors.num_anchors

    def response_size(self, exemplar_size: int, search_size: int) -> int:
        """Side ``R`` of the score maps (17 for 127/255 AlexNet, 19 for 271, 21 for 287).

        Both head branches apply the same valid 3×3 conv to exemplar and search
        features, so it cancels: ``R = f(S) − f(Z) + 1``, ``f(Z)`` after the
        neck's template crop; with a neck the geometry is checked to be centred
        (:func:`~siamtrack.models.necks.response_geometry`).
        """
        neck = getattr(self, "neck", None)
        if neck is None and self.layers is None:
            return self.backbone.feature_size(search_size) - self.backbone.feature_size(exemplar_size) + 1
        return response_geometry(self.backbone, self.layers, getattr(neck, "template_crop", None), exemplar_size,
                                 search_size)

    def _features(self, x: torch.Tensor, template: bool) -> torch.Tensor | list[torch.Tensor]:
        """What the head takes: one map, or one per level for a multi-level head."""
        features = embed(self.backbone, getattr(self, "neck", None), self.layers, x, template)
        return features[0] if len(features) == 1 else features

    def template_branch(self, z: torch.Tensor) -> tuple[torch.Tensor, ...]:
        """``[B, 3, Z, Z]`` exemplars → ``(cls_kernel, loc_kernel)`` per level (shapes per head)."""
        return self.head.template(self._features(z, template=True))

    def search_branch(self, x: torch.Tensor, *kernels: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``[N, 3, S, S]`` crops and the template kernels (batch 1 or N) → ``cls [N, 2k, R, R]``, ``loc [N, 4k, R, R]``."""
        return self.head.search(self._features(x, template=False), *kernels)

    def forward(self, z: torch.Tensor, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``[B, 3, Z, Z]``, ``[B, 3, S, S]`` → ``(cls [B, 2k, R, R], loc [B, 4k, R, R])``."""
        return self.search_branch(x, *self.template_branch(z))


# The anchor set is built from config beside the network (configs/model/siamrpn*.yaml: net.anchors);
# it is registered here, with the model that takes it, since targets/ knows nothing of models/.
register_part(AnchorGenerator)
