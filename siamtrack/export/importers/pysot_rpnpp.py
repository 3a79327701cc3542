"""pysot's SiamRPN++ (``siamrpn_r50_l234_dwxcorr``, ``siamrpn_mobilev2_l234_dwxcorr``) → a siamtrack SiamRPN.

Reached through :func:`siamtrack.export.importers.pysot.load` when the
config's ``BACKBONE.TYPE`` is ``resnet50`` or ``mobilenetv2``. pysot's
``ModelBuilder`` for these experiments, and the siamtrack modules it becomes:

* backbone ``resnet50`` (``used_layers``, pysot's ``resnet_atrous``) or
  ``mobilenetv2`` (``width_mult``, ``used_layers``, pysot's ``mobile_v2``) →
  :class:`~siamtrack.models.backbones.pysot_nets.PysotResNet50` /
  :class:`~siamtrack.models.backbones.pysot_nets.PysotMobileNetV2`, whose
  module names are pysot's (``backbone.*`` maps onto itself);
* neck ``AdjustAllLayer(in_channels, out_channels, center_size)``: per level a
  1×1 conv (no bias) + BN, and a feature map narrower than 20 cropped to its
  centre ``center_size`` → :class:`~siamtrack.models.necks.AdjustNeck`, which
  crops the template's maps (pysot's width rule picks exactly those for its
  crop sizes; sizes where it would not are refused) — ``neck.downsample<l+2>``
  (``neck.downsample`` for one level) becomes ``neck.levels.<l>``;
* head ``MultiRPN(anchor_num, in_channels, weighted)``: a ``DepthwiseRPN(k, c, c)``
  per level (``rpn_head.rpn<l+2>`` → ``head.levels.<l>``), averaged with
  ``softmax(cls_weight)`` / ``softmax(loc_weight)`` or a plain mean →
  :class:`~siamtrack.models.rpn.MultiRPN`.

Anchors and tracker settings are read as for pysot's AlexNet model; the input
is raw BGR 0–255, as pysot's trackers crop cv2 frames (no ImageNet
normalisation in the graph).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from torch import nn

from siamtrack.export.importers.state_dict import WeightImportError
from siamtrack.models.backbones.pysot_nets import PysotMobileNetV2, PysotResNet50
from siamtrack.models.necks import AdjustNeck
from siamtrack.models.rpn import MultiRPN
from siamtrack.models.siamrpn import SiamRPN
from siamtrack.targets.anchors import AnchorGenerator

__all__ = ["BACKBONES", "Architecture", "parse_architecture", "build_network", "key_modules"]

#: pysot ``BACKBONE.TYPE`` → (its ``KWARGS`` defaults, the layers it can publish, the family of the bundle).
BACKBONES: dict[str, tuple[dict[str, Any], tuple[int, ...], str]] = {
    "resnet50": ({"used_layers": [2, 3, 4]}, (2, 3, 4), "siamrpnpp_r50"),
    "mobilenetv2": ({"width_mult": 1.0, "used_layers": [3, 5, 7]}, (1, 2, 3, 4, 5, 6, 7), "siamrpnpp_mobilenetv2"),
}
_ADJUST = {"in_channels": None, "out_channels": None, "center_size": 7}
_MULTI_RPN = {"anchor_num": 5, "in_channels": None, "weighted": False}
#: pysot's AdjustLayer crops a map narrower than this.
_CROP_BELOW = 20


@dataclass(frozen=True)
class Architecture:
    """A SiamRPN++ config's network, checked (see :func:`parse_architecture`)."""

    backbone: str
    width_mult: float
    layers: list[int]
    adjust_in: list[int]
    adjust_out: list[int]
    center_size: int
    anchor_num: int
    weighted: bool

    @property
    def family(self) -> str:
        return BACKBONES[self.backbone][2]

    def describe(self) -> dict[str, Any]:
        """Plain description for the bundle's ``source.architecture``."""
        return {"backbone": self.backbone, "width_mult": self.width_mult, "used_layers": self.layers,
                "adjust": "AdjustAllLayer", "adjust_in": self.adjust_in, "adjust_out": self.adjust_out,
                "center_size": self.center_size, "rpn": "MultiRPN", "weighted": self.weighted}


def _ints(value: Any, name: str, where: str) -> list[int]:
    if not isinstance(value, list) or not value or not all(isinstance(v, int) and not isinstance(v, bool) and v > 0
                                                          for v in value):
        raise WeightImportError(f"pysot config {where}: {name} must be a non-empty list of positive integers, "
                                f"got {value!r}")
    return list(value)


def _backbone(arch: str, kwargs: dict[str, Any], where: str) -> tuple[nn.Module, list[int], list[int]]:
    """The pysot-layout backbone (random weights), the used layers and their channels."""
    from siamtrack.export.importers.pysot import _kwargs, finite_positive  # shared pysot config readers

    defaults, known, _ = BACKBONES[arch]
    kw = _kwargs(kwargs, defaults, "BACKBONE.KWARGS", where)
    layers = _ints(kw["used_layers"], "BACKBONE.KWARGS.used_layers", where)
    if layers != sorted(set(layers)) or not set(layers) <= set(known):
        raise WeightImportError(f"pysot config {where}: BACKBONE.KWARGS.used_layers {layers} must be increasing, "
                                f"from {list(known)}")
    if arch == "resnet50":
        net = PysotResNet50(last_layer=f"layer{layers[-1]}", bn_eval=True, imagenet_input=False)
        return net, layers, [net.info(f"layer{i}").channels for i in layers]
    width = finite_positive(kw["width_mult"], "BACKBONE.KWARGS.width_mult", where)
    # pysot builds all seven stages whatever used_layers says, so its checkpoints hold them all
    net = PysotMobileNetV2(width=width, last_layer=7, bn_eval=True, imagenet_input=False)
    return net, layers, [net.info(f"layer{i}").channels for i in layers]


def parse_architecture(cfg: dict[str, Any], where: str) -> tuple[Architecture, nn.Module]:
    """Check the network sections of a merged SiamRPN++ config; ``(architecture, its backbone)``.

    Raises:
        WeightImportError: naming the first unsupported or inconsistent key.
    """
    from siamtrack.export.importers.pysot import _kwargs, _number

    arch = cfg["BACKBONE"]["TYPE"]
    backbone, layers, channels = _backbone(arch, cfg["BACKBONE"]["KWARGS"], where)
    adjust = cfg["ADJUST"]
    if not adjust["ADJUST"] or adjust["TYPE"] != "AdjustAllLayer":
        raise WeightImportError(f"pysot config {where}: the {arch} SiamRPN++ model needs ADJUST.ADJUST true with "
                                f"TYPE AdjustAllLayer (got ADJUST {adjust['ADJUST']}, TYPE {adjust['TYPE']!r})")
    neck = _kwargs(adjust["KWARGS"], _ADJUST, "ADJUST.KWARGS", where)
    adjust_in = _ints(neck["in_channels"], "ADJUST.KWARGS.in_channels", where)
    adjust_out = _ints(neck["out_channels"], "ADJUST.KWARGS.out_channels", where)
    if adjust_in != channels:
        raise WeightImportError(f"pysot config {where}: ADJUST.KWARGS.in_channels is {adjust_in}, but layers "
                                f"{layers} of the {arch} backbone give {channels} channels")
    if len(adjust_out) != len(adjust_in):
        raise WeightImportError(f"pysot config {where}: ADJUST.KWARGS.out_channels {adjust_out} must have one entry "
                                f"per input level ({len(adjust_in)})")
    center = _number(neck["center_size"], "ADJUST.KWARGS.center_size", where, lo=1, integer=True)
    rpn = cfg["RPN"]
    if rpn["TYPE"] != "MultiRPN":
        raise WeightImportError(f"pysot config {where}: RPN.TYPE {rpn['TYPE']!r} is not supported with the {arch} "
                                "backbone (only 'MultiRPN', the l234 dwxcorr head)")
    head = _kwargs(rpn["KWARGS"], _MULTI_RPN, "RPN.KWARGS", where)
    if _ints(head["in_channels"], "RPN.KWARGS.in_channels", where) != adjust_out:
        raise WeightImportError(f"pysot config {where}: RPN.KWARGS.in_channels {head['in_channels']} must equal "
                                f"ADJUST.KWARGS.out_channels {adjust_out}")
    if not isinstance(head["weighted"], bool):
        raise WeightImportError(f"pysot config {where}: RPN.KWARGS.weighted must be true or false, "
                                f"got {head['weighted']!r}")
    anchor_num = _number(head["anchor_num"], "RPN.KWARGS.anchor_num", where, lo=1, integer=True)
    width = float(cfg["BACKBONE"]["KWARGS"].get("width_mult", 1.0)) if arch == "mobilenetv2" else 1.0
    return Architecture(arch, width, layers, adjust_in, adjust_out, center, anchor_num, head["weighted"]), backbone


def build_network(arch: Architecture, backbone: nn.Module, anchors: AnchorGenerator, exemplar_size: int,
                  search_size: int, where: str) -> SiamRPN:
    """The siamtrack network of ``arch`` (random weights), its crops checked against pysot's crop rule."""
    neck = AdjustNeck(arch.adjust_in, arch.adjust_out, template_crop=arch.center_size)
    head = MultiRPN(arch.adjust_out, num_anchors=arch.anchor_num, weighted=arch.weighted)
    model = SiamRPN(backbone, head, anchors, neck=neck, layers=[f"layer{i}" for i in arch.layers])
    name = f"layer{arch.layers[0]}"
    fz, fs = backbone.feature_size(exemplar_size, name), backbone.feature_size(search_size, name)
    if not fz < _CROP_BELOW <= fs:
        raise WeightImportError(f"pysot config {where}: exemplar {exemplar_size} / search {search_size} give "
                                f"{fz}×{fz} / {fs}×{fs} feature maps; pysot's neck crops every map narrower than "
                                f"{_CROP_BELOW}, i.e. exactly the exemplar's only when it is below and the search "
                                f"crop's at or above {_CROP_BELOW} (e.g. search_size 255)")
    try:
        model.response_size(exemplar_size, search_size)
    except ValueError as exc:
        raise WeightImportError(f"pysot config {where}: {exc}") from None
    return model


def key_modules(arch: Architecture) -> list[tuple[str, str]]:
    """``(siamtrack module, pysot module)`` pairs covering every tensor of the network."""
    levels = range(len(arch.layers))
    neck = [("neck.levels.0", "neck.downsample.downsample")] if len(arch.layers) == 1 else \
        [(f"neck.levels.{i}", f"neck.downsample{i + 2}.downsample") for i in levels]
    head = [(f"head.levels.{i}", f"rpn_head.rpn{i + 2}") for i in levels]
    weights = [("head.cls_weight", "rpn_head.cls_weight"), ("head.loc_weight", "rpn_head.loc_weight")] \
        if arch.weighted else []
    return [("backbone", "backbone"), *neck, *head, *weights]
