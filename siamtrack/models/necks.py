"""Between a backbone and a head: feature levels, the adjust neck, the template crop, and the response geometry.

A padded backbone (torchvision's MobileNetV2, ResNet) maps a 127 exemplar to
16×16 (pysot's variants: 15×15) features whose outer cells mostly see the zero
border. pysot's SiamRPN++ centre-crops the template's map to 7×7 before
correlating, which also keeps the kernel small; :class:`AdjustNeck` does the
same (``template_crop``) after its 1×1 conv + BN per level.

Geometry (:func:`response_geometry`): with stride ``s`` and the template
crop starting at feature ``c0``, response cell ``r`` of a ``Z`` exemplar in
an ``S`` search crop corresponds to the displacement
``d(r) = s · (r − c0) − (S − Z) / 2`` search-crop pixels (the backbone's own
offset cancels, both branches share it). The runtime reads
``d(r) = s · (r − (R − 1) / 2)``; the two agree exactly when the search map is
``(S − Z) / s`` cells wider than the exemplar map and the crop is centred
(``c0 = (F_Z − k) / 2``), which is checked, not assumed.
"""

from __future__ import annotations

from typing import Callable, Sequence

import torch
from torch import nn

from siamtrack.models.backbones.base import Backbone
from siamtrack.models.registry import register_part

__all__ = ["AdjustNeck", "centre_crop", "embed", "make_neck", "response_geometry"]


def centre_crop(x: torch.Tensor, size: int) -> torch.Tensor:
    """``[B, C, H, W]`` → its centre ``[B, C, size, size]`` (``H − size`` even; a slice, so memory format is kept)."""
    h, w = x.shape[-2:]
    top, left = (h - size) // 2, (w - size) // 2
    return x[:, :, top:top + size, left:left + size]


@register_part
class AdjustNeck(nn.Module):
    """SiamRPN++'s adjust layers: per feature level a 1×1 conv (no bias) + BN to ``out_channels``.

    Template maps are then centre-cropped to ``template_crop`` (pysot: 7); search
    maps are not. pysot decides by width (``< 20``); here the branch says it,
    which gives the same result for pysot's 127 / 255 crops and stays right
    for any other size.

    Args:
        in_channels: Channels of each level, e.g. ``[512, 1024, 2048]``.
        out_channels: Channels after the neck (one number for every level, or one per level); ``None``:
            no adjust layer, the features pass unchanged (only the template crop), e.g. to track with
            ImageNet features and no training at all.
        template_crop: Side of the template's centre crop; ``None``: no crop.
        norm: A BatchNorm after each 1×1 conv (pysot); without, the neck is one linear map per level.
        identity_init: Start each 1×1 conv as the identity (needs ``out == in`` and no ``norm``): training
            then starts from the pretrained features' own correlation, the tracker they make untrained.
    """

    def __init__(self, in_channels: int | Sequence[int], out_channels: int | Sequence[int] | None = 256,
                 template_crop: int | None = 7, norm: bool = True, identity_init: bool = False):
        super().__init__()
        ins = [int(in_channels)] if isinstance(in_channels, int) else [int(c) for c in in_channels]
        if out_channels is None:
            outs = list(ins)
        else:
            outs = [int(out_channels)] * len(ins) if isinstance(out_channels, int) else [int(c) for c in out_channels]
        if len(outs) != len(ins):
            raise ValueError(f"AdjustNeck: {len(ins)} input levels but {len(outs)} output widths {outs}")
        if template_crop is not None and int(template_crop) < 1:
            raise ValueError(f"AdjustNeck template_crop must be >= 1 or null, got {template_crop}")
        if identity_init and (norm or outs != ins):
            raise ValueError(f"AdjustNeck identity_init needs out_channels equal to in_channels {ins} (got {outs}) "
                             "and norm=false")
        self.levels = nn.ModuleList(nn.Identity() if out_channels is None else
                                    nn.Sequential(nn.Conv2d(i, o, 1, bias=False), *([nn.BatchNorm2d(o)] if norm else []))
                                    for i, o in zip(ins, outs))
        if identity_init:
            for level in self.levels:
                nn.init.dirac_(level[0].weight)
        self.out_channels = outs
        self.template_crop = None if template_crop is None else int(template_crop)

    def forward(self, features: Sequence[torch.Tensor], template: bool) -> list[torch.Tensor]:
        """``L`` maps ``[B, C_l, H, W]`` → ``L`` maps ``[B, out_l, k, k]`` (template) or ``[B, out_l, H, W]``."""
        if len(features) != len(self.levels):
            raise ValueError(f"AdjustNeck has {len(self.levels)} levels, got {len(features)} feature maps")
        out = [level(x) for level, x in zip(self.levels, features)]
        return [centre_crop(x, self.template_crop) for x in out] if template and self.template_crop else out


NeckFactory = Callable[..., AdjustNeck]


def make_neck(neck: AdjustNeck | NeckFactory | None, backbone: Backbone, layers: Sequence[str]) -> AdjustNeck | None:
    """The neck module: a ``_partial_`` factory gets the backbone's channels of ``layers``."""
    if neck is None or isinstance(neck, nn.Module):
        return neck
    return neck(in_channels=[backbone.info(name).channels for name in layers])


def embed(backbone: Backbone, neck: AdjustNeck | None, layers: Sequence[str] | None, x: torch.Tensor,
          template: bool) -> list[torch.Tensor]:
    """``[B, 3, H, W]`` crops → the feature maps a head correlates (one per level).

    Args:
        backbone: The shared embedding.
        neck: Optional :class:`AdjustNeck`.
        layers: Backbone maps to take (``None``: its output only).
        x: Exemplar or search crops.
        template: Whether ``x`` are exemplars (the neck crops those).
    """
    if layers is None:
        features = [backbone(x)]
    else:
        maps = backbone.forward_intermediates(x, tuple(layers))
        features = [maps[name] for name in layers]
    return neck(features, template) if neck is not None else features


def response_geometry(backbone: Backbone, layers: Sequence[str] | None, crop: int | None, exemplar_size: int,
                      search_size: int) -> int:
    """Side ``R`` of the response of ``exemplar_size`` / ``search_size`` crops, checked to be centred.

    Every level must give the same sizes (they are averaged cell by cell).

    Raises:
        ValueError: when the response centre would not map to the search-crop
            centre (a search map not ``(S − Z) / stride`` cells wider than the
            exemplar map, or a crop that cannot be centred), or levels disagree,
            naming the sizes and what to change.
    """
    names = list(layers) if layers is not None else [backbone.feature_info[-1].name]
    sizes = set()
    for name in names:
        stride = backbone.info(name).stride
        fz, fs = backbone.feature_size(exemplar_size, name), backbone.feature_size(search_size, name)
        k = crop if crop is not None else fz
        if k > fz or (fz - k) % 2:
            raise ValueError(f"template crop {k} cannot be centred in the {fz}×{fz} exemplar map of {name} "
                             f"(exemplar {exemplar_size}); choose a crop of the same parity, at most {fz}")
        if (fs - fz) * stride != search_size - exemplar_size:
            raise ValueError(f"{type(backbone).__name__}.{name}: a {exemplar_size} exemplar gives {fz}×{fz} and a "
                             f"{search_size} search crop {fs}×{fs} features at stride {stride}; the response centre "
                             f"is then off the crop centre by {(search_size - exemplar_size - (fs - fz) * stride) / 2}"
                             f" px. Use sizes whose difference is a multiple of {stride} (e.g. 127 and 255)")
        sizes.add(fs - k + 1)
    if len(sizes) != 1:
        raise ValueError(f"feature levels {names} give responses of different sides {sorted(sizes)}")
    return sizes.pop()
