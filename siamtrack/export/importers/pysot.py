"""pysot (STVIR/pysot) SiamRPN / SiamRPN++ → a siamtrack SiamRPN.

Three of pysot's experiments: the AlexNet depth-wise ``siamrpn_alex_dwxcorr``
(this module) and SiamRPN++ ``siamrpn_r50_l234_dwxcorr`` /
``siamrpn_mobilev2_l234_dwxcorr`` (:mod:`siamtrack.export.importers.pysot_rpnpp`,
chosen by ``BACKBONE.TYPE``), which share the config reading, anchors and
tracker settings here.

pysot builds its network from a YAML experiment config merged over the
defaults of ``pysot/core/config.py`` (``ModelBuilder``: backbone, optional
neck ``ADJUST``, RPN head, optional mask). This importer reads that YAML with
``yaml.safe_load`` (plain data only: a tag that names Python code is refused),
applies the same defaults for the keys it reads, and rebuilds the network
from siamtrack's own modules:

* Backbone ``alexnetlegacy`` (one ``features`` Sequential, the published
  model's key names) or ``alexnet`` (``layer1`` … ``layer5``), width
  ``int(c · width_mult)`` for c in 96/256/384/384/256: conv 11×11 s2, BN,
  maxpool 3/2, ReLU; conv 5×5, BN, maxpool, ReLU; conv 3×3, BN, ReLU (×2);
  conv 3×3, BN. Unlike SiamFC's AlexNet, no convolution is grouped and conv5
  has a BN: siamtrack's AlexNet with ``groups=1, conv5_bn=True``. pysot pools
  before the ReLU, siamtrack after; max-pooling and ReLU commute exactly
  (``max(relu(a), relu(b)) == relu(max(a, b))``), so the outputs are identical.
* Head ``DepthwiseRPN(anchor_num, in_channels, out_channels)``: per output
  (cls ``2k``, loc ``4k``) a ``DepthwiseXCorr`` — 3×3 conv (no bias) + BN + ReLU
  on template and search features, depth-wise cross-correlation, 1×1 conv
  (no bias) + BN + ReLU + 1×1 conv. Same module layout as siamtrack's
  :class:`~siamtrack.models.rpn.DepthwiseRPN`; ``rpn_head.*`` becomes ``head.*``.
  Channel order: pysot reads ``cls`` as ``[B, 2, k, R, R]`` and ``loc`` as
  ``[4, k·R·R]``, i.e. the anchor order of :mod:`siamtrack.targets.anchors`.
* Anchors (``ANCHOR``): stride 8, ratios ``h / w``, scales; the tracker's
  score map ``(INSTANCE_SIZE − EXEMPLAR_SIZE) // STRIDE + 1 + BASE_SIZE``
  (AlexNet: 287 → 21 with ``BASE_SIZE: 0``) must equal the network's, and
  the grid is centred as siamtrack's (``−(R // 2) · stride + stride · i``).
  pysot truncates anchor sides to integers (``ws = int(sqrt(stride² / r))``,
  ``hs = int(ws · r)``, e.g. 104 × 32 for ratio 0.33 where the exact shape is
  111.4 × 36.8); the regressions were trained against those shapes, so the
  anchors are built with ``rounding="pysot"``.
* Tracker (``TRACK``): ``PENALTY_K``, ``WINDOW_INFLUENCE``, ``LR``,
  ``EXEMPLAR_SIZE``, ``INSTANCE_SIZE`` (the search size), ``CONTEXT_AMOUNT``;
  boxes are clipped to sides ≥ 10 px as in pysot's ``_bbox_clip``. pysot's
  size penalty pads with ``(w + h) / 2`` whatever ``CONTEXT_AMOUNT`` says; the
  runtime uses the bundle's context for both, the same for the published 0.5.
* Input: pysot feeds cv2's BGR frames as raw 0–255 floats.

Not imported: masks (SiamMask), the refine head, the long-term tracker, other
backbones (ResNet-18/34); each is refused by name.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
import yaml

from siamtrack.export.bounded_build import build_checked, file_values
from siamtrack.export.importers import pysot_rpnpp
from siamtrack.export.importers.base import ImportedModel
from siamtrack.export.importers.state_dict import (WeightImportError, check_renamed, finite_positive, load_renamed,
                                                   read_state_dict)
from siamtrack.export.onnx_export import ExportSpec
from siamtrack.models.backbones.alexnet import AlexNet
from siamtrack.models.rpn import DepthwiseRPN
from siamtrack.models.siamrpn import SiamRPN
from siamtrack.targets.anchors import AnchorGenerator

__all__ = ["NAME", "DEFAULTS", "INPUT", "BACKBONE_KEYS", "Common", "Settings", "read_config", "parse_common",
           "parse_settings", "build_model", "check_score_size", "load"]

NAME = "pysot"

#: ``pysot/core/config.py`` defaults of every key this importer reads (a YAML names only what it changes).
DEFAULTS: dict[str, dict[str, Any]] = {
    "BACKBONE": {"TYPE": "res50", "KWARGS": {}},
    "ADJUST": {"ADJUST": True, "TYPE": "AdjustAllLayer", "KWARGS": {}},
    "RPN": {"TYPE": "MultiRPN", "KWARGS": {}},
    "MASK": {"MASK": False, "TYPE": "MaskCorr", "KWARGS": {}},
    "REFINE": {"REFINE": False, "TYPE": "Refine"},
    "ANCHOR": {"STRIDE": 8, "RATIOS": [0.33, 0.5, 1, 2, 3], "SCALES": [8], "ANCHOR_NUM": 5},
    "TRACK": {"TYPE": "SiamRPNTracker", "PENALTY_K": 0.04, "WINDOW_INFLUENCE": 0.44, "LR": 0.4,
              "EXEMPLAR_SIZE": 127, "INSTANCE_SIZE": 255, "BASE_SIZE": 8, "CONTEXT_AMOUNT": 0.5},
}

#: Further keys pysot's config defines in those sections; read by pysot's training or long-term
#: tracker only, so accepted and ignored. Any other key is refused, as pysot's yacs merge refuses it.
_IGNORED = {
    "BACKBONE": {"PRETRAINED", "TRAIN_LAYERS", "LAYERS_LR", "TRAIN_EPOCH"},
    "TRACK": {"LOST_INSTANCE_SIZE", "CONFIDENCE_LOW", "CONFIDENCE_HIGH", "MASK_THERSHOLD", "MASK_OUTPUT_SIZE"},
}
_TOP_LEVEL = set(DEFAULTS) | {"META_ARC", "CUDA", "TRAIN", "DATASET"}

#: Raw BGR pixels 0–255, as pysot's trackers crop cv2 frames.
INPUT: dict[str, Any] = {"layout": "NCHW", "colour_order": "BGR", "range": [0, 255],
                         "mean": [0.0, 0.0, 0.0], "std": [1.0, 1.0, 1.0]}

_ALEXNET_WIDTHS = (96, 256, 384, 384, 256)

#: siamtrack backbone module → pysot module, per ``BACKBONE.TYPE``. In ``alexnetlegacy``'s
#: ``features`` the pools and ReLUs take indices 2, 3, 6, 7, 10 and 13.
_OURS = ("conv1.0", "conv1.1", "conv2.0", "conv2.1", "conv3.0", "conv3.1", "conv4.0", "conv4.1",
         "conv5.0", "conv5.1")
BACKBONE_KEYS: dict[str, tuple[str, ...]] = {
    "alexnetlegacy": tuple(f"features.{i}" for i in (0, 1, 4, 5, 8, 9, 11, 12, 14, 15)),
    "alexnet": tuple(f"layer{i}.{j}" for i in range(1, 6) for j in (0, 1)),
}
_HEAD_KEYS = (("head.cls", "rpn_head.cls"), ("head.loc", "rpn_head.loc"))
_RPN_KWARGS = {"anchor_num": 5, "in_channels": 256, "out_channels": 256}  # DepthwiseRPN's defaults


def read_config(path: str | Path) -> dict[str, Any]:
    """A pysot experiment YAML merged over pysot's defaults (sections read by the importer only).

    Raises:
        WeightImportError: naming the file and key, for a missing file, YAML that
            is not plain data (e.g. ``!!python/object``), an unknown section or key.
    """
    path = Path(path)
    if not path.is_file():
        raise WeightImportError(f"pysot config {path} does not exist")
    try:
        raw = yaml.safe_load(path.read_text(encoding="utf-8"))
    except yaml.YAMLError as exc:
        raise WeightImportError(f"pysot config {path} is not plain YAML data ({exc})") from exc
    except UnicodeDecodeError as exc:
        raise WeightImportError(f"pysot config {path} is not UTF-8 text (byte {exc.start}: {exc.reason}); "
                                "save it as UTF-8") from exc
    except RecursionError as exc:
        raise WeightImportError(f"pysot config {path} is nested too deeply to be a pysot config") from exc
    if not isinstance(raw, dict):
        raise WeightImportError(f"pysot config {path} must be a YAML mapping, got {type(raw).__name__}")
    unknown = sorted(set(raw) - _TOP_LEVEL)
    if unknown:
        raise WeightImportError(f"pysot config {path}: unknown top-level key(s) {unknown}; pysot knows "
                                f"{sorted(_TOP_LEVEL)}")
    arc = raw.get("META_ARC")
    merged: dict[str, Any] = {"META_ARC": None if arc is None else str(arc)}  # recorded in bundle.json as text
    for section, defaults in DEFAULTS.items():
        given = raw.get(section) or {}
        if not isinstance(given, dict):
            raise WeightImportError(f"pysot config {path}: {section} must be a mapping, got {given!r}")
        unknown = sorted(set(given) - set(defaults) - _IGNORED.get(section, set()))
        if unknown:
            raise WeightImportError(f"pysot config {path}: unknown key(s) {[f'{section}.{k}' for k in unknown]}")
        merged[section] = {**defaults, **{k: v for k, v in given.items() if k in defaults}}
    return merged


def _number(value: Any, name: str, where: str, lo: float | None = None, hi: float | None = None,
            integer: bool = False) -> float | int:
    ok = not isinstance(value, bool) and isinstance(value, (int, float)) and math.isfinite(value)
    ok = ok and (not integer or float(value).is_integer()) and (lo is None or value >= lo) \
        and (hi is None or value <= hi)
    if not ok:
        kind = "an integer" if integer else "a number"
        bounds = f" in [{lo}, {hi}]" if hi is not None else (f" >= {lo}" if lo is not None else "")
        raise WeightImportError(f"pysot config {where}: {name} must be {kind}{bounds}, got {value!r}")
    return int(value) if integer else float(value)


def _kwargs(given: Any, allowed: dict[str, Any], name: str, where: str) -> dict[str, Any]:
    given = given or {}
    if not isinstance(given, dict):
        raise WeightImportError(f"pysot config {where}: {name} must be a mapping, got {given!r}")
    unknown = sorted(set(given) - set(allowed))
    if unknown:
        raise WeightImportError(f"pysot config {where}: unknown key(s) {[f'{name}.{k}' for k in unknown]} "
                                f"(known: {sorted(allowed)})")
    return {**allowed, **given}


def _refuse_unsupported(cfg: dict[str, Any], where: str) -> None:
    kind = cfg["BACKBONE"]["TYPE"]
    if kind not in BACKBONE_KEYS and kind not in pysot_rpnpp.BACKBONES:
        raise WeightImportError(
            f"pysot config {where}: BACKBONE.TYPE {kind!r} is not supported; siamtrack imports pysot's AlexNet "
            f"SiamRPN ({sorted(BACKBONE_KEYS)}) and SiamRPN++ ({sorted(pysot_rpnpp.BACKBONES)}, l234 dwxcorr)")
    if cfg["MASK"]["MASK"] or cfg["REFINE"]["REFINE"]:
        raise WeightImportError(f"pysot config {where}: MASK/REFINE (SiamMask) is not supported")
    if cfg["TRACK"]["TYPE"] != "SiamRPNTracker":
        raise WeightImportError(f"pysot config {where}: TRACK.TYPE {cfg['TRACK']['TYPE']!r} is not supported; "
                                "siamtrack's runtime follows pysot's 'SiamRPNTracker'")
    if kind in pysot_rpnpp.BACKBONES:
        return  # its neck and head are checked by pysot_rpnpp.parse_architecture
    if cfg["ADJUST"]["ADJUST"]:
        raise WeightImportError(f"pysot config {where}: ADJUST.ADJUST is true (an {cfg['ADJUST']['TYPE']} neck); "
                                "the AlexNet model has none: set ADJUST: {ADJUST: False} as "
                                "experiments/siamrpn_alex_dwxcorr does")
    if cfg["RPN"]["TYPE"] != "DepthwiseRPN":
        raise WeightImportError(f"pysot config {where}: RPN.TYPE {cfg['RPN']['TYPE']!r} is not supported "
                                "(only 'DepthwiseRPN', the siamrpn_alex_dwxcorr head)")


@dataclass(frozen=True)
class Common:
    """What every pysot SiamRPN config says about anchors, crops and the tracker, checked."""

    stride: int
    ratios: list[float]
    scales: list[float]
    exemplar_size: int
    search_size: int
    base_size: int
    context: float
    tracker: dict[str, Any]

    @property
    def anchor_num(self) -> int:
        return len(self.ratios) * len(self.scales)


@dataclass(frozen=True)
class Settings(Common):
    """What a pysot AlexNet config says about the network, on top of :class:`Common` (see :func:`parse_settings`)."""

    backbone: str
    width_mult: float
    channels: list[int]
    in_channels: int
    hidden: int


def parse_common(cfg: dict[str, Any], where: str, search_size: int | None, rpn_anchor_num: Any) -> Common:
    """``ANCHOR`` and ``TRACK`` of a merged config; ``RPN.KWARGS.anchor_num`` is checked against the anchors.

    Raises:
        WeightImportError: naming the first inconsistent or mistyped key.
    """
    anchor, track = cfg["ANCHOR"], cfg["TRACK"]
    stride = _number(anchor["STRIDE"], "ANCHOR.STRIDE", where, lo=1, integer=True)
    for name in ("RATIOS", "SCALES"):
        if not isinstance(anchor[name], list) or not anchor[name]:
            raise WeightImportError(f"pysot config {where}: ANCHOR.{name} must be a non-empty list, "
                                    f"got {anchor[name]!r}")
    ratios = [_number(r, "ANCHOR.RATIOS", where, lo=1e-9) for r in anchor["RATIOS"]]
    scales = [_number(v, "ANCHOR.SCALES", where, lo=1e-9) for v in anchor["SCALES"]]
    k = len(ratios) * len(scales)
    for name, value in (("ANCHOR.ANCHOR_NUM", anchor["ANCHOR_NUM"]), ("RPN.KWARGS.anchor_num", rpn_anchor_num)):
        if value != k:
            raise WeightImportError(f"pysot config {where}: {name} is {value}, but RATIOS × SCALES give {k} anchors")
    if stride != 8:
        raise WeightImportError(f"pysot config {where}: ANCHOR.STRIDE is {stride}; the backbone's stride is 8")
    tracker = {
        "penalty_k": _number(track["PENALTY_K"], "TRACK.PENALTY_K", where, lo=0),
        "window_influence": _number(track["WINDOW_INFLUENCE"], "TRACK.WINDOW_INFLUENCE", where, lo=0, hi=1),
        "lr": _number(track["LR"], "TRACK.LR", where, lo=0, hi=1),
        "min_size": 10.0,  # pysot's _bbox_clip keeps both sides >= 10 px
        "top_k": 0,        # siamtrack's optional NMS candidates: pysot has none
        "nms_iou": 0.5,
    }
    return Common(
        stride=stride, ratios=ratios, scales=scales,
        exemplar_size=_number(track["EXEMPLAR_SIZE"], "TRACK.EXEMPLAR_SIZE", where, lo=1, integer=True),
        search_size=int(search_size) if search_size else _number(track["INSTANCE_SIZE"], "TRACK.INSTANCE_SIZE",
                                                                 where, lo=1, integer=True),
        base_size=_number(track["BASE_SIZE"], "TRACK.BASE_SIZE", where, lo=0, integer=True),
        context=_number(track["CONTEXT_AMOUNT"], "TRACK.CONTEXT_AMOUNT", where, lo=1e-9),
        tracker=tracker)


def parse_settings(cfg: dict[str, Any], where: str, search_size: int | None = None) -> Settings:
    """Check a merged config (:func:`read_config`) for the AlexNet SiamRPN and read its numbers.

    Raises:
        WeightImportError: naming the first unsupported, inconsistent or mistyped key.
    """
    _refuse_unsupported(cfg, where)
    kwargs = _kwargs(cfg["BACKBONE"]["KWARGS"], {"width_mult": 1.0}, "BACKBONE.KWARGS", where)
    width_mult = finite_positive(kwargs["width_mult"], "BACKBONE.KWARGS.width_mult", where)
    channels = [int(c * width_mult) for c in _ALEXNET_WIDTHS]  # pysot's rounding, not siamtrack's even widths
    rpn = _kwargs(cfg["RPN"]["KWARGS"], _RPN_KWARGS, "RPN.KWARGS", where)
    rpn = {k: _number(v, f"RPN.KWARGS.{k}", where, lo=1, integer=True) for k, v in rpn.items()}
    common = parse_common(cfg, where, search_size, rpn["anchor_num"])
    if rpn["in_channels"] != channels[-1]:
        raise WeightImportError(f"pysot config {where}: RPN.KWARGS.in_channels is {rpn['in_channels']}, but the "
                                f"{cfg['BACKBONE']['TYPE']} backbone (width_mult {width_mult:g}) gives "
                                f"{channels[-1]} channels")
    return Settings(**vars(common), backbone=cfg["BACKBONE"]["TYPE"], width_mult=width_mult, channels=channels,
                    in_channels=rpn["in_channels"], hidden=rpn["out_channels"])


def check_score_size(model: SiamRPN, common: Common, where: str, hint: str) -> None:
    """The network's score map must be pysot's tracker's ``(INSTANCE − EXEMPLAR) // STRIDE + 1 + BASE_SIZE``, odd."""
    z, s = common.exemplar_size, common.search_size
    r = model.response_size(z, s)
    pysot_r = (s - z) // common.stride + 1 + common.base_size
    if r != pysot_r:
        raise WeightImportError(f"pysot config {where}: pysot's tracker expects a {pysot_r}×{pysot_r} score map "
                                f"((INSTANCE_SIZE {s} − EXEMPLAR_SIZE {z}) // {common.stride} + 1 + BASE_SIZE "
                                f"{common.base_size}) but the network gives {r}×{r}; {hint}")
    if r % 2 == 0:
        raise WeightImportError(f"search size {s} gives an even score map ({r}×{r}), where pysot's anchor grid "
                                "is off-centre by half a cell; choose a size giving an odd map (e.g. 255, 271, 287)")


def build_model(st: Settings, where: str) -> SiamRPN:
    """The siamtrack network of ``st`` (random weights), its score map checked against pysot's tracker."""
    # pysot's regressions were trained against its integer-truncated anchor shapes
    anchors = AnchorGenerator(st.stride, st.ratios, st.scales, rounding="pysot")
    model = SiamRPN(AlexNet(channels=st.channels, groups=1, conv5_bn=True),
                    DepthwiseRPN(st.in_channels, num_anchors=st.anchor_num, hidden=st.hidden), anchors)
    check_score_size(model, st, where, "the AlexNet model needs BASE_SIZE: 0")
    return model


def load(checkpoint: str | Path, config: str | Path | None = None,
         search_size: int | None = None) -> ImportedModel:
    """Rebuild pysot's ``ModelBuilder`` (``siamrpn_alex_dwxcorr``, ``siamrpn_r50_l234_dwxcorr``,
    ``siamrpn_mobilev2_l234_dwxcorr``) as a siamtrack :class:`SiamRPN`.

    Args:
        checkpoint: The model's ``.pth`` (a state dict, or pysot's snapshot
            ``{"state_dict": ...}``; ``module.`` prefixes are dropped).
        config: The experiment's ``config.yaml`` (required).
        search_size: Search crop side at tracking time (default ``TRACK.INSTANCE_SIZE``).

    Raises:
        WeightImportError: for a missing/unsupported config (the key is named) or a
            checkpoint that does not fit it (the key is named).
    """
    if config is None:
        raise WeightImportError("source pysot needs config=<its experiments/<name>/config.yaml>")
    where = str(config)
    cfg = read_config(config)
    _refuse_unsupported(cfg, where)
    if cfg["BACKBONE"]["TYPE"] in pysot_rpnpp.BACKBONES:
        return _load_rpnpp(cfg, checkpoint, where, search_size)
    st = parse_settings(cfg, where, search_size)
    with torch.device("meta"):  # the config's own checks (score-map size) come before the checkpoint is read
        build_model(st, where)
    state = read_state_dict(checkpoint)
    modules = [*((f"backbone.{ours}", f"backbone.{theirs}") for ours, theirs in zip(_OURS, BACKBONE_KEYS[st.backbone])),
               *_HEAD_KEYS]
    architecture = f"pysot's ModelBuilder ({st.backbone} width_mult {st.width_mult:g} + DepthwiseRPN) of {where}"
    # The config's sizes (width_mult) are checked against the checkpoint's tensors before the network is allocated.
    model = build_checked(lambda: build_model(st, where), f"checkpoint {checkpoint} with {where}",
                          file_values(state.values()), error=WeightImportError,
                          check=lambda net: check_renamed(net, state, modules, str(checkpoint), architecture))
    load_renamed(model, state, modules, str(checkpoint), architecture)
    spec = ExportSpec(family="siamrpn", head_type="rpn", exemplar_size=st.exemplar_size,
                      search_size=st.search_size, context=st.context, input=dict(INPUT), tracker=dict(st.tracker))
    architecture = {"meta_arc": cfg["META_ARC"], "backbone": st.backbone, "width_mult": st.width_mult,
                    "channels": st.channels, "rpn": "DepthwiseRPN", "anchor_num": st.anchor_num,
                    "in_channels": st.in_channels, "out_channels": st.hidden, "anchor_stride": st.stride,
                    "anchor_ratios": st.ratios, "anchor_scales": st.scales, "anchor_rounding": "pysot"}
    return ImportedModel(model.eval(), spec, architecture)


def _load_rpnpp(cfg: dict[str, Any], checkpoint: str | Path, where: str, search_size: int | None) -> ImportedModel:
    """:func:`load` for the SiamRPN++ experiments (:mod:`~siamtrack.export.importers.pysot_rpnpp`).

    The config's sizes (``width_mult``) are checked against the checkpoint's tensors on the ``meta``
    device before the network is allocated (:func:`~siamtrack.export.bounded_build.build_checked`).
    """
    with torch.device("meta"):  # parse_architecture builds the backbone it describes: measure it only
        arch, _ = pysot_rpnpp.parse_architecture(cfg, where)
    common = parse_common(cfg, where, search_size, arch.anchor_num)

    def build() -> SiamRPN:
        anchors = AnchorGenerator(common.stride, common.ratios, common.scales, rounding="pysot")
        backbone = pysot_rpnpp.parse_architecture(cfg, where)[1]
        return pysot_rpnpp.build_network(arch, backbone, anchors, common.exemplar_size, common.search_size, where)

    with torch.device("meta"):  # the config's own checks come before the checkpoint is read
        check_score_size(build(), common, where, "set TRACK.BASE_SIZE: 8 as pysot's SiamRPN++ configs do")
    state = read_state_dict(checkpoint)
    modules = pysot_rpnpp.key_modules(arch)
    architecture = f"pysot's ModelBuilder ({arch.backbone} + AdjustAllLayer + MultiRPN) of {where}"
    model = build_checked(build, f"checkpoint {checkpoint} with {where}", file_values(state.values()),
                          error=WeightImportError,
                          check=lambda net: check_renamed(net, state, modules, str(checkpoint), architecture))
    load_renamed(model, state, modules, str(checkpoint), architecture)
    spec = ExportSpec(family=arch.family, head_type="rpn", exemplar_size=common.exemplar_size,
                      search_size=common.search_size, context=common.context, input=dict(INPUT),
                      tracker=dict(common.tracker))
    architecture = {"meta_arc": cfg["META_ARC"], **arch.describe(), "anchor_num": arch.anchor_num,
                    "anchor_stride": common.stride, "anchor_ratios": common.ratios, "anchor_scales": common.scales,
                    "anchor_rounding": "pysot"}
    return ImportedModel(model.eval(), spec, architecture)
