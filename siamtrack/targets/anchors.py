"""SiamRPN anchors, box encoding and anchor assignment: pure functions of geometry.

Anchor order — the one convention shared by the RPN heads, the losses, the
export metadata and the runtime decoder (Li et al. 2018; pysot):

* ``k = len(ratios) · len(scales)`` anchor shapes, ratio-major: shape
  ``a = i_ratio · len(scales) + i_scale``. A ratio is ``h / w``; shape ``a``
  has ``w = stride · scale / sqrt(ratio)``, ``h = stride · scale · sqrt(ratio)``
  (area ``(stride · scale)²``, 64² by default) with ``rounding="exact"`` (the
  default; Li et al.'s definition, no tool truncates it), or pysot's integer
  shapes with ``rounding="pysot"`` -- ``ws = int(sqrt(stride² / ratio))``,
  ``hs = int(ws · ratio)``, then ``w = ws · scale``, ``h = hs · scale``
  (``pysot/utils/anchor.py`` ``Anchors.generate_anchors``, which pysot's
  trained SiamRPN weights expect): for stride 8, ratios ``[0.33, 0.5, 1, 2, 3]``
  and scale 8 that is ``104×32, 88×40, 64×64, 40×80, 32×96`` instead of
  ``111.4×36.8, 90.5×45.3, 64×64, 45.3×90.5, 37.0×110.9``.
* The anchor set of an ``R × R`` score map has ``A = k · R²`` rows,
  anchor-major: row ``a · R² + y · R + x``.
* ``cls`` ``[B, 2k, R, R]``: channel ``c · k + a``, ``c = 0`` background,
  ``c = 1`` foreground, so ``cls.reshape(B, 2, A)`` lists the rows above.
* ``loc`` ``[B, 4k, R, R]``: channel ``j · k + a``, ``j`` indexing
  ``(dx, dy, dw, dh)``, so ``loc.reshape(B, 4, A)`` lists the rows above.

Cell ``i`` of the score map sits at search-crop coordinate
``S / 2 + (i − (R − 1) / 2) · stride`` (continuous coordinates of
:mod:`siamtrack.geometry`), the same rule as
:func:`siamtrack.targets.score_maps.cell_positions`. For the odd ``R`` of
AlexNet (17, 19, 21) that is the integer offset ``−(R // 2) · stride + stride · i``
from the crop centre, and the central anchor sits exactly on the crop centre.

Box encoding (eq. 12): ``δ = ((tx − ax) / aw, (ty − ay) / ah, ln(tw / aw), ln(th / ah))``
with centre-size boxes; :func:`decode` is its inverse (eqs. 21–24).
"""

from __future__ import annotations

import math
import zlib
from dataclasses import dataclass
from typing import Any, Sequence

import torch

from siamtrack.torchvision_loader import load_torchvision

__all__ = [
    "ANCHOR_ORDER",
    "DEFAULT_RATIOS",
    "ROUNDINGS",
    "AnchorGenerator",
    "AssignConfig",
    "anchor_deltas",
    "assign_targets",
    "box_seeds",
    "decode",
    "encode",
]

#: Human-readable statement of the row order, written into bundles.
ANCHOR_ORDER = "row = a * R * R + y * R + x; cls channel = c * k + a (c: 0 bg, 1 fg); loc channel = j * k + a (j: dx, dy, dw, dh)"

DEFAULT_RATIOS = (0.33, 0.5, 1.0, 2.0, 3.0)

#: Anchor-shape conventions: ``exact`` (continuous, the default) and ``pysot`` (integer-truncated).
ROUNDINGS = ("exact", "pysot")

#: ``dw``/``dh`` are clamped to this before ``exp`` when decoding (torchvision's
#: ``log(1000 / 16)``): an untrained head must not produce infinite boxes.
DELTA_CLIP = math.log(1000.0 / 16)


class AnchorGenerator:
    """The anchor shapes of an RPN head and their grid over a score map.

    Plain data (not a module): the network carries it so the task, the export
    and the runtime metadata all read one definition.

    Args:
        stride: Score-map stride in search-crop pixels (the backbone's total stride).
        ratios: Aspect ratios ``h / w``.
        scales: Anchor scales in units of ``stride``.
        rounding: ``"exact"`` (default): the continuous shapes above;
            ``"pysot"``: pysot's integer-truncated shapes (module docstring).
            Written into the bundle's ``anchors`` block with the anchor set, so
            the runtime decodes against the same shapes.
    """

    def __init__(self, stride: int = 8, ratios: Sequence[float] = DEFAULT_RATIOS,
                 scales: Sequence[float] = (8.0,), rounding: str = "exact"):
        self.stride = int(stride)
        self.ratios = tuple(float(r) for r in ratios)
        self.scales = tuple(float(s) for s in scales)
        self.rounding = str(rounding)
        if self.stride < 1 or not self.ratios or not self.scales:
            raise ValueError(f"need stride >= 1 and at least one ratio and scale, got {stride}, {ratios}, {scales}")
        if min(self.ratios) <= 0 or min(self.scales) <= 0:
            raise ValueError(f"ratios and scales must be positive, got {self.ratios}, {self.scales}")
        if self.rounding not in ROUNDINGS:
            raise ValueError(f"anchors.rounding must be one of {ROUNDINGS} (model.net.anchors.rounding), "
                             f"got {rounding!r}")

    @property
    def num_anchors(self) -> int:
        """``k``: anchors per score-map cell."""
        return len(self.ratios) * len(self.scales)

    def shapes(self) -> torch.Tensor:
        """``[k, 2]`` float32 ``(w, h)`` of each anchor shape, ratio-major (per ``rounding``)."""
        if self.rounding == "pysot":
            out = []
            for r in self.ratios:
                # pysot's Anchors.generate_anchors: int() truncates (not rounds) both sides of the base box
                ws = int(math.sqrt(self.stride * self.stride / r))
                hs = int(ws * r)
                out += [(ws * s, hs * s) for s in self.scales]
        else:
            out = [(self.stride * s / math.sqrt(r), self.stride * s * math.sqrt(r))
                   for r in self.ratios for s in self.scales]
        return torch.tensor(out, dtype=torch.float32)

    def offsets(self, score_size: int) -> torch.Tensor:
        """``[R]`` float32 cell positions relative to the crop centre: ``(i − (R − 1) / 2) · stride``."""
        # 2i − (R − 1) is an integer, so the offsets are exact (multiples of stride / 2).
        idx = torch.arange(score_size, dtype=torch.float32)
        return (2 * idx - (score_size - 1)) * (self.stride / 2)

    def grid(self, score_size: int, centre: float = 0.0, device=None) -> torch.Tensor:
        """All anchors as centre-size boxes in the documented row order.

        Args:
            score_size: Side ``R`` of the score map.
            centre: Coordinate of the crop centre (``S / 2`` for search-crop
                pixels; 0 for offsets relative to the centre).
            device: Device of the result.

        Returns:
            ``[k · R², 4]`` float32 ``(cx, cy, w, h)``; row ``a · R² + y · R + x``.
        """
        pos = self.offsets(score_size) + centre
        k, r2 = self.num_anchors, score_size * score_size
        cy, cx = torch.meshgrid(pos, pos, indexing="ij")  # [R, R], row y, column x
        shapes = self.shapes()
        out = torch.empty(k, r2, 4)
        out[:, :, 0] = cx.reshape(1, r2)
        out[:, :, 1] = cy.reshape(1, r2)
        out[:, :, 2:] = shapes[:, None, :]
        return out.reshape(k * r2, 4).to(device)

    def to_meta(self, score_size: int) -> dict[str, Any]:
        """The bundle's ``anchors`` block: the exact anchor set plus how it was made.

        ``boxes`` are ``(cx, cy, w, h)`` in search-crop pixels relative to the
        crop centre, so the runtime decodes without regenerating the grid.
        """
        return {
            "stride": self.stride,
            "ratios": list(self.ratios),
            "scales": list(self.scales),
            "rounding": self.rounding,
            "num_anchors": self.num_anchors,
            "score_size": int(score_size),
            "order": ANCHOR_ORDER,
            "format": "cx_cy_w_h relative to the search-crop centre, search-crop pixels",
            "boxes": self.grid(score_size).tolist(),
        }

    def __repr__(self) -> str:
        return (f"AnchorGenerator(stride={self.stride}, ratios={self.ratios}, scales={self.scales}, "
                f"rounding={self.rounding!r})")


def encode(boxes: torch.Tensor, anchors: torch.Tensor) -> torch.Tensor:
    """Regression targets of ``boxes`` against ``anchors`` (eq. 12).

    Args:
        boxes: ``[..., 4]`` ``(cx, cy, w, h)`` targets (broadcast against ``anchors``).
        anchors: ``[..., 4]`` ``(cx, cy, w, h)`` anchors.

    Returns:
        ``[..., 4]`` ``(dx, dy, dw, dh)``.
    """
    d_xy = (boxes[..., :2] - anchors[..., :2]) / anchors[..., 2:]
    d_wh = torch.log(boxes[..., 2:] / anchors[..., 2:])
    return torch.cat([d_xy, d_wh], dim=-1)


def anchor_deltas(loc: torch.Tensor) -> torch.Tensor:
    """A head's ``loc`` ``[B, 4k, R, R]`` (channel ``j · k + a``) as fp32 ``[B, A, 4]`` rows in anchor order."""
    return loc.float().reshape(loc.shape[0], 4, -1).transpose(1, 2)


def decode(deltas: torch.Tensor, anchors: torch.Tensor, clip: float = DELTA_CLIP) -> torch.Tensor:
    """Inverse of :func:`encode` (eqs. 21–24); ``dw``/``dh`` clamped to ``±clip`` first.

    Args:
        deltas: ``[..., 4]`` ``(dx, dy, dw, dh)``.
        anchors: ``[..., 4]`` ``(cx, cy, w, h)``.
        clip: Bound on ``|dw|``, ``|dh|`` (the default keeps ``exp`` finite).

    Returns:
        ``[..., 4]`` ``(cx, cy, w, h)``.
    """
    xy = anchors[..., :2] + deltas[..., :2] * anchors[..., 2:]
    wh = anchors[..., 2:] * torch.exp(deltas[..., 2:].clamp(-clip, clip))
    return torch.cat([xy, wh], dim=-1)


@dataclass(frozen=True)
class AssignConfig:
    """Anchor assignment and sampling settings (SiamRPN / pysot defaults).

    Attributes:
        pos_iou: IoU above which an anchor is positive.
        neg_iou: IoU below which an anchor is negative (in between: ignored).
        max_pos: Most positives sampled per pair.
        num_samples: Sampling budget per pair; negatives are capped at
            ``num_samples − max_pos`` (so at most ``num_samples`` in all).
        neg_pair_samples: Negatives sampled per negative pair.
        neg_pair_radius: A negative pair's negatives are anchors whose cell lies
            within this many cells (Chebyshev) of the projected target centre —
            the hard negatives where a distractor would be mistaken for it.
        best_positive: Also make each target's best-overlapping anchor(s)
            positive (Faster R-CNN's first rule; pysot has no such rule). Without it a
            target whose size or shape no anchor fits to ``pos_iou`` (with the
            single 64² scale, one more than ~25 % larger or smaller) has no
            positive at all: its pair teaches no regression, and every anchor on
            it below ``neg_iou`` is trained as background.
    """

    pos_iou: float = 0.6
    neg_iou: float = 0.3
    max_pos: int = 16
    num_samples: int = 64
    neg_pair_samples: int = 16
    neg_pair_radius: int = 3
    best_positive: bool = False

    def __post_init__(self) -> None:
        if not 0.0 <= self.neg_iou <= self.pos_iou <= 1.0:
            raise ValueError(f"need 0 <= neg_iou <= pos_iou <= 1, got {self.neg_iou}, {self.pos_iou}")
        if not 0 <= self.max_pos <= self.num_samples or self.neg_pair_samples < 0 or self.neg_pair_radius < 0:
            raise ValueError(f"bad sampling caps in {self}")


def box_seeds(boxes: torch.Tensor) -> list[int]:
    """One sampling seed per pair, a pure function of its box (CRC-32 of the float32 bytes).

    The box is already a pure function of the pair's ``(seed, index)``, so the
    sampling is reproducible across resumes without the data path carrying seeds.

    Args:
        boxes: ``[B, 4]`` boxes.

    Returns:
        ``B`` non-negative ints.
    """
    rows = boxes.detach().to("cpu", torch.float32).contiguous().numpy()
    return [zlib.crc32(row.tobytes()) for row in rows]


def _sample(mask: torch.Tensor, cap: int, generator: torch.Generator) -> torch.Tensor:
    """Indices of at most ``cap`` ``True`` entries of ``mask``, drawn uniformly without replacement."""
    idx = mask.nonzero().flatten()
    if len(idx) <= cap:
        return idx
    return idx[torch.randperm(len(idx), generator=generator)[:cap]]


@torch.no_grad()
def assign_targets(anchors: torch.Tensor, boxes: torch.Tensor, cfg: AssignConfig, seeds: Sequence[int],
                   negative: torch.Tensor | None = None, stride: int = 8) -> tuple[torch.Tensor, torch.Tensor]:
    """Labels and regression targets of every anchor for a batch of pairs.

    Positive pair: IoU ``> pos_iou`` (or, with ``cfg.best_positive``, the
    pair's highest IoU, if above 0) → candidate positive, other anchors with
    IoU ``< neg_iou`` → candidate negative, others ignored; then at most
    ``max_pos`` positives and ``num_samples − max_pos`` negatives are kept at
    random, the rest ignored.
    Negative pair (the search crop shows no target): only negatives, the
    ``neg_pair_samples`` drawn among anchors within ``neg_pair_radius`` cells of
    the box centre (where the target is projected to be) or, when the box
    centre lies off the anchor grid (the data path parks negatives' boxes
    outside the crop), of the crop centre.

    Args:
        anchors: ``[A, 4]`` ``(cx, cy, w, h)`` in search-crop pixels (:meth:`AnchorGenerator.grid`).
        boxes: ``[B, 4]`` targets ``(x, y, w, h)`` in search-crop pixels.
        cfg: Thresholds and caps.
        seeds: ``B`` sampling seeds, one per pair (e.g. :func:`box_seeds`).
        negative: Optional ``[B]`` bool, ``True`` for negative pairs; ``None``: all positive.
        stride: Cell size in crop pixels (for the negative-pair window).

    Returns:
        ``(labels, deltas)``: ``[B, A]`` int64 in ``{1 positive, 0 negative,
        −1 ignored}`` and ``[B, A, 4]`` float32 targets of :func:`encode`
        (meaningful on positives only); both on ``anchors``' device.
    """
    device = anchors.device
    # Tiny tensors, and torch.Generator sampling is simplest on the CPU.
    anchors = anchors.detach().float().cpu()
    boxes = boxes.detach().float().cpu()
    b = boxes.shape[0]
    if len(seeds) != b:
        raise ValueError(f"{len(seeds)} seeds for {b} boxes")
    negative = torch.zeros(b, dtype=torch.bool) if negative is None else negative.detach().cpu().bool().reshape(b)
    ops = load_torchvision("SiamRPN anchor assignment").ops  # imported here: only the RPN family needs it
    targets = ops.box_convert(boxes, "xywh", "cxcywh")
    iou = ops.box_iou(ops.box_convert(anchors, "cxcywh", "xyxy"), ops.box_convert(boxes, "xywh", "xyxy")).T  # [B, A]
    labels = torch.full(iou.shape, -1, dtype=torch.int64)
    window = cfg.neg_pair_radius * stride
    lo, hi = anchors[:, :2].min(0).values - stride, anchors[:, :2].max(0).values + stride
    centre = (lo + hi) / 2  # the search-crop centre: the anchor grid is symmetric about it
    for i in range(b):
        gen = torch.Generator().manual_seed(int(seeds[i]))
        if negative[i]:
            # A negative's box may be parked outside the crop (siamtrack.data.augment.negative_box);
            # then the tracker's prior, the crop centre, is where a decoy would be mistaken for it.
            where = targets[i, :2] if ((targets[i, :2] >= lo) & (targets[i, :2] <= hi)).all() else centre
            near = ((anchors[:, :2] - where).abs() <= window).all(1)
            labels[i, _sample(near, cfg.neg_pair_samples, gen)] = 0
            continue
        candidates = iou[i] > cfg.pos_iou
        best = iou[i].max()
        if cfg.best_positive and best > 0:
            candidates |= iou[i] >= best - 1e-6  # ties up to float rounding (equal-area anchors)
        pos = _sample(candidates, cfg.max_pos, gen)
        neg = _sample((iou[i] < cfg.neg_iou) & ~candidates, cfg.num_samples - cfg.max_pos, gen)
        labels[i, pos] = 1
        labels[i, neg] = 0
    deltas = encode(targets[:, None, :], anchors[None])
    return labels.to(device), deltas.to(device)
