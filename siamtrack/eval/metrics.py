"""One-pass evaluation metrics, numpy only: the OTB protocol and the GOT-10k protocol.

Which toolkit each matches (both checked against the ``got10k`` package on the
same result files, ``tests/test_got10k_interop.py`` / ``tests/test_got10k_protocol.py``):

* **One-pass / OTB** (:func:`evaluate_sequence`, :func:`aggregate`): the GOT-10k
  toolkit's ``ExperimentOTB`` exactly -- its success score, precision score,
  success rate and both curves (the table's AUC, P@20 and SR@.5) -- *not*
  ``ExperimentGOT10k``, which counts frames differently (next item). The
  normalised precision (NP@.2) follows TrackingNet's definition, which no
  toolkit here computes; CLE is the plain mean centre error.
* **GOT-10k** (:func:`evaluate_got10k_sequence`, :func:`aggregate_got10k`): the
  toolkit's ``ExperimentGOT10k`` (``subset="val"``) exactly -- AO, SR@0.5 and
  SR@0.75 (the table's AO, SR0.50, SR0.75); conventions in the section below.

One-pass conventions (see DESIGN.md, "Metrics"):

* Boxes are ``(x, y, w, h)`` in continuous coordinates; IoU has no ``+1``
  (:func:`siamtrack.geometry.iou_xywh`) and is clipped to ``[0, 1]`` (floating
  point can put a box's IoU with itself an ulp above 1).
* Frame 0 is the initialisation: its prediction is replaced by the ground truth
  and it counts as a perfect frame, as ``ExperimentOTB`` does.
* Success curve: fraction of frames with IoU **strictly greater** than each of
  21 thresholds in ``[0, 1]``; AUC is the mean of that curve.
* Precision curve: fraction of frames with centre error **at most** each of
  ``0 … 50`` pixels; precision@20 is the 20-pixel point.
* A frame whose ground truth is absent -- a row containing NaN (unannotated or
  target not visible) or an empty box (``w <= 0`` or ``h <= 0``, how some
  datasets mark a target out of view) -- is left out of every overlap /
  centre-error average and counted in ``num_excluded`` (see
  :func:`target_present`). Detection-style metrics
  (:mod:`siamtrack.eval.detection`) do use those frames, as negatives.
* Normalised precision (TrackingNet, Müller et al. 2018): the centre error is
  divided per axis by the ground-truth size, ``hypot(dx / w_gt, dy / h_gt)``,
  so it no longer favours large targets; its curve spans ``0 … 0.5`` in 51
  steps with "at most" thresholds, and tables report the 0.2 point
  (``norm_precision20``, as pytracking reports LaSOT / TrackingNet) while the
  curve's mean is kept as ``norm_precision_auc``.
* Over a benchmark, curves are computed per sequence and then averaged, so every
  sequence weighs the same whatever its length.

GOT-10k protocol (``got10k.experiments.ExperimentGOT10k.report`` and
``got10k.utils.metrics.rect_iou``, got10k 0.1.3):

* **Frame 0 is dropped** (not counted as a perfect frame): IoUs of frames
  ``1 … T−1`` only.
* **Boxes are clipped to the image** ``(W, H)`` -- prediction and ground truth
  alike -- the toolkit's way, which is not an intersection with the image:
  ``x ← clip(x, 0, W)``, ``y ← clip(y, 0, H)``, then ``w ← clip(w, 0, W − x)``,
  ``h ← clip(h, 0, H − y)`` with the clipped ``x``, ``y``. A box sticking out on
  the right / bottom is cut at the border; one sticking out on the left / top
  is *moved* inside, keeping its width (``(−5, 0, 20, 10)`` in a 100-wide image
  becomes ``(0, 0, 20, 10)``, not ``(0, 0, 15, 10)``). See :func:`clip_to_image`.
  The toolkit takes ``(W, H)`` from ``meta_info.ini``'s ``resolution``; siamtrack
  from the decoded frame, the same numbers for GOT-10k.
* IoU of the clipped boxes, continuous, clipped to ``[0, 1]`` (the toolkit adds
  ``eps = 2.2e-16`` to the union: a difference below ``1e-15`` for boxes of a
  pixel or more).
* **Absent frames**: the toolkit counts the frames whose ``cover.label`` is
  ``> 0``. :func:`siamtrack.data.readers.load_got10k` with ``min_cover=1`` (what
  ``siamtrack-eval benchmark=got10k`` uses) blanks the ground truth of exactly
  those with cover 0 -- and of frames with ``absence.label = 1``, which the
  toolkit would count if their cover were > 0 (a note in the reader's report
  names the sequences that have any); frames without a target are left out here.
* **Frames are pooled over sequences**: AO is the mean IoU over every counted
  frame of every sequence (a long sequence weighs more), SR@t the fraction of
  them with IoU **strictly greater** than ``t`` (``np.mean(ious > 0.5)``);
  SR@0.75 is the toolkit's success curve at 0.75 (its ``report`` prints only
  SR@0.5). The success curve has 101 thresholds in ``[0, 1]``. Several runs of
  a sequence (the toolkit's repetitions of stochastic trackers) are pooled too.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Iterable

import numpy as np

from siamtrack.geometry import box_center, iou_xywh

__all__ = [
    "SUCCESS_THRESHOLDS",
    "PRECISION_THRESHOLDS",
    "PRECISION_PIXELS",
    "SUCCESS_IOU",
    "iou_xywh",
    "NORM_PRECISION_THRESHOLDS",
    "NORM_PRECISION_AT",
    "target_present",
    "center_error",
    "normalized_center_error",
    "success_curve",
    "success_auc",
    "precision_curve",
    "SequenceMetrics",
    "AggregateMetrics",
    "evaluate_sequence",
    "aggregate",
    "aggregate_by_attribute",
    "paired_bootstrap",
    "GOT10K_THRESHOLDS",
    "clip_to_image",
    "got10k_ious",
    "Got10kSequenceMetrics",
    "Got10kMetrics",
    "evaluate_got10k_sequence",
    "aggregate_got10k",
]

#: IoU thresholds of the success plot (GOT-10k / OTB: 21 points in [0, 1]).
SUCCESS_THRESHOLDS: np.ndarray = np.linspace(0.0, 1.0, 21)
#: Centre-error thresholds of the precision plot, in pixels.
PRECISION_THRESHOLDS: np.ndarray = np.arange(0, 51, dtype=np.float64)
#: The precision reported in tables: centre error within this many pixels.
PRECISION_PIXELS: float = 20.0
#: The success rate reported in tables: IoU strictly above this value.
SUCCESS_IOU: float = 0.5
#: Thresholds of the normalised precision curve (error in ground-truth sizes).
NORM_PRECISION_THRESHOLDS: np.ndarray = np.linspace(0.0, 0.5, 51)
#: The normalised precision reported in tables: normalised error at most this value.
NORM_PRECISION_AT: float = 0.2
#: IoU thresholds of ``ExperimentGOT10k``'s success curve (101 points in [0, 1]; index 50 is 0.5, 75 is 0.75).
GOT10K_THRESHOLDS: np.ndarray = np.linspace(0.0, 1.0, 101)


def target_present(gt: np.ndarray) -> np.ndarray:
    """Which ground-truth rows hold a target.

    Args:
        gt: ``[..., 4]`` ground-truth ``(x, y, w, h)`` boxes.

    Returns:
        ``[...]`` bool: True where the row is finite with ``w > 0`` and ``h > 0``;
        False for NaN rows and empty boxes (the target is absent or unannotated).
    """
    gt = np.asarray(gt, dtype=np.float64)
    with np.errstate(invalid="ignore"):
        return np.isfinite(gt).all(axis=-1) & (gt[..., 2] > 0) & (gt[..., 3] > 0)


def center_error(pred: np.ndarray, gt: np.ndarray) -> np.ndarray:
    """Euclidean distance between box centres.

    Args:
        pred: ``[T, 4]`` predicted ``(x, y, w, h)`` boxes.
        gt: ``[T, 4]`` ground-truth boxes.

    Returns:
        ``[T]`` centre errors in pixels (NaN where either box has NaN).
    """
    diff = box_center(pred) - box_center(gt)
    return np.hypot(diff[..., 0], diff[..., 1])


def normalized_center_error(pred: np.ndarray, gt: np.ndarray) -> np.ndarray:
    """Centre error measured in ground-truth sizes (TrackingNet's normalised precision).

    Args:
        pred: ``[T, 4]`` predicted ``(x, y, w, h)`` boxes.
        gt: ``[T, 4]`` ground-truth boxes with positive ``w`` and ``h``.

    Returns:
        ``[T]`` ``hypot((cx_p - cx_g) / w_g, (cy_p - cy_g) / h_g)``; 0.5 means half a
        target size away.
    """
    gt = np.asarray(gt, dtype=np.float64)
    diff = (box_center(pred) - box_center(gt)) / gt[..., 2:]
    return np.hypot(diff[..., 0], diff[..., 1])


def _as_1d(values: np.ndarray, what: str) -> np.ndarray:
    arr = np.asarray(values, dtype=np.float64).reshape(-1)
    if arr.size == 0:
        raise ValueError(f"{what}: need at least one frame")
    return arr


def success_curve(ious: np.ndarray, thresholds: np.ndarray = SUCCESS_THRESHOLDS) -> np.ndarray:
    """Fraction of frames whose IoU is strictly greater than each threshold.

    Args:
        ious: ``[T]`` per-frame IoU (valid frames only).
        thresholds: ``[K]`` IoU thresholds.

    Returns:
        ``[K]`` success rates in ``[0, 1]``.
    """
    ious = _as_1d(ious, "success_curve")
    # Strict ">" as in the OTB and GOT-10k toolkits: a frame at exactly 0.5 fails at 0.5.
    return (ious[:, None] > np.asarray(thresholds, dtype=np.float64)[None, :]).mean(axis=0)


def success_auc(curve: np.ndarray) -> float:
    """Area under a success curve sampled at evenly spaced thresholds (its mean).

    Args:
        curve: ``[K]`` success rates.

    Returns:
        AUC in ``[0, 1]``.
    """
    return float(np.mean(_as_1d(curve, "success_auc")))


def precision_curve(errors: np.ndarray, thresholds: np.ndarray = PRECISION_THRESHOLDS) -> np.ndarray:
    """Fraction of frames whose centre error is at most each threshold.

    Args:
        errors: ``[T]`` per-frame centre errors in pixels (valid frames only).
        thresholds: ``[K]`` pixel thresholds.

    Returns:
        ``[K]`` precisions in ``[0, 1]``.
    """
    errors = _as_1d(errors, "precision_curve")
    return (errors[:, None] <= np.asarray(thresholds, dtype=np.float64)[None, :]).mean(axis=0)


@dataclass
class SequenceMetrics:
    """Metrics of one tracker on one sequence.

    Attributes:
        name: Sequence name.
        ious: ``[T]`` per-frame IoU; NaN on excluded frames.
        errors: ``[T]`` per-frame centre error in pixels; NaN on excluded frames.
        success: ``[K]`` success curve over ``success_thresholds``.
        precision: ``[P]`` precision curve over ``precision_thresholds``.
        auc: Success AUC (mean of ``success``).
        precision20: Fraction of valid frames with centre error ≤ 20 px.
        success_rate: Fraction of valid frames with IoU > 0.5.
        mean_iou: Mean IoU over valid frames.
        cle: Mean centre location error over valid frames, in pixels.
        num_frames: Frames in the sequence, excluded ones included.
        num_excluded: Frames left out because their ground truth is absent.
        norm_errors: ``[T]`` normalised centre errors; NaN on excluded frames.
        norm_precision: ``[N]`` normalised precision curve over ``norm_precision_thresholds``.
        norm_precision20: Fraction of valid frames with normalised error ≤ 0.2.
        norm_precision_auc: Mean of ``norm_precision``.
        attributes: The sequence's attribute tags.
        success_thresholds: ``[K]`` IoU thresholds.
        precision_thresholds: ``[P]`` pixel thresholds.
        norm_precision_thresholds: ``[N]`` normalised-error thresholds.
    """

    name: str
    ious: np.ndarray
    errors: np.ndarray
    success: np.ndarray
    precision: np.ndarray
    auc: float
    precision20: float
    success_rate: float
    mean_iou: float
    cle: float
    num_frames: int
    num_excluded: int
    norm_errors: np.ndarray = field(default_factory=lambda: np.zeros(0))
    norm_precision: np.ndarray = field(default_factory=lambda: np.zeros(0))
    norm_precision20: float = float("nan")
    norm_precision_auc: float = float("nan")
    attributes: tuple[str, ...] = ()
    success_thresholds: np.ndarray = field(default_factory=lambda: SUCCESS_THRESHOLDS.copy())
    precision_thresholds: np.ndarray = field(default_factory=lambda: PRECISION_THRESHOLDS.copy())
    norm_precision_thresholds: np.ndarray = field(default_factory=lambda: NORM_PRECISION_THRESHOLDS.copy())

    def to_dict(self) -> dict:
        """Plain-Python view (lists and floats), ready for JSON."""
        return _plain(asdict(self))


@dataclass
class AggregateMetrics:
    """Metrics of one tracker over a benchmark: per-sequence figures averaged.

    Attributes:
        success: ``[K]`` mean of the per-sequence success curves.
        precision: ``[P]`` mean of the per-sequence precision curves.
        auc: Mean of ``success`` (equals the mean per-sequence AUC).
        precision20: Mean per-sequence precision@20.
        success_rate: Mean per-sequence success rate (IoU > 0.5).
        mean_iou: Mean per-sequence mean IoU.
        cle: Mean per-sequence centre location error, in pixels.
        num_sequences: Sequences averaged.
        num_frames: Frames over all sequences, excluded ones included.
        num_excluded: Frames excluded over all sequences.
        success_thresholds: ``[K]`` IoU thresholds.
        precision_thresholds: ``[P]`` pixel thresholds.
        norm_precision: ``[N]`` mean of the per-sequence normalised precision curves.
        norm_precision20: Mean per-sequence normalised precision at 0.2.
        norm_precision_auc: Mean of ``norm_precision``.
        norm_precision_thresholds: ``[N]`` normalised-error thresholds.
    """

    success: np.ndarray
    precision: np.ndarray
    auc: float
    precision20: float
    success_rate: float
    mean_iou: float
    cle: float
    num_sequences: int
    num_frames: int
    num_excluded: int
    success_thresholds: np.ndarray
    precision_thresholds: np.ndarray
    norm_precision: np.ndarray = field(default_factory=lambda: np.zeros(0))
    norm_precision20: float = float("nan")
    norm_precision_auc: float = float("nan")
    norm_precision_thresholds: np.ndarray = field(default_factory=lambda: NORM_PRECISION_THRESHOLDS.copy())

    def to_dict(self) -> dict:
        """Plain-Python view (lists and floats), ready for JSON."""
        return _plain(asdict(self))


def _plain(value):
    """Recursively turn numpy arrays / scalars into lists and Python numbers."""
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    return value


def _check_boxes(pred: np.ndarray, gt: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    pred = np.array(pred, dtype=np.float64)  # a copy: frame 0 is overwritten below
    gt = np.asarray(gt, dtype=np.float64)
    if pred.ndim != 2 or pred.shape[1] != 4 or pred.shape != gt.shape or len(gt) == 0:
        raise ValueError(f"pred and gt must both be [T, 4] with T >= 1, got {pred.shape} and {gt.shape}")
    if not target_present(gt[0]):
        raise ValueError("ground truth of frame 0 (the initialisation) must be a box with positive size, "
                         f"got {gt[0].tolist()} (NaN / empty boxes mark absent targets)")
    # A tracker must output a box on every frame; a silent NaN would otherwise count as a
    # miss or vanish from averages depending on the metric, so refuse it loudly.
    bad = np.flatnonzero(~np.isfinite(pred[1:]).all(axis=1)) + 1
    if bad.size:
        raise ValueError(f"predictions are not finite on frames {bad[:10].tolist()}"
                         f"{' ...' if bad.size > 10 else ''}")
    return pred, gt


def evaluate_sequence(pred: np.ndarray, gt: np.ndarray, name: str = "",
                      success_thresholds: np.ndarray = SUCCESS_THRESHOLDS,
                      precision_thresholds: np.ndarray = PRECISION_THRESHOLDS,
                      attributes: Iterable[str] = (),
                      norm_precision_thresholds: np.ndarray = NORM_PRECISION_THRESHOLDS) -> SequenceMetrics:
    """One-pass metrics of one sequence.

    Args:
        pred: ``[T, 4]`` predicted ``(x, y, w, h)``; row 0 is replaced by ``gt[0]``.
        gt: ``[T, 4]`` ground truth; absent rows (NaN or empty box, see
            :func:`target_present`) are excluded and counted.
        name: Sequence name to carry along.
        success_thresholds: ``[K]`` IoU thresholds.
        precision_thresholds: ``[P]`` pixel thresholds.
        attributes: The sequence's tags, carried along for per-attribute breakdowns.
        norm_precision_thresholds: ``[N]`` normalised-error thresholds.

    Returns:
        The sequence's :class:`SequenceMetrics`.

    Raises:
        ValueError: on mismatched shapes, NaN ground truth on frame 0 or
            non-finite predictions.
    """
    pred, gt = _check_boxes(pred, gt)
    pred[0] = gt[0]
    valid = target_present(gt)
    ious = np.full(len(gt), np.nan)
    errors = np.full(len(gt), np.nan)
    norm_errors = np.full(len(gt), np.nan)
    # Clipped to [0, 1] as the GOT-10k toolkit does: for fractional boxes, rounding can put a
    # box's IoU with itself an ulp above 1, which would pass the success threshold 1.0.
    ious[valid] = np.clip(iou_xywh(pred[valid], gt[valid]), 0.0, 1.0)
    errors[valid] = center_error(pred[valid], gt[valid])
    norm_errors[valid] = normalized_center_error(pred[valid], gt[valid])
    success = success_curve(ious[valid], success_thresholds)
    norm_curve = precision_curve(norm_errors[valid], norm_precision_thresholds)
    return SequenceMetrics(
        name=name,
        ious=ious,
        errors=errors,
        success=success,
        precision=precision_curve(errors[valid], precision_thresholds),
        auc=success_auc(success),
        precision20=float(np.mean(errors[valid] <= PRECISION_PIXELS)),
        success_rate=float(np.mean(ious[valid] > SUCCESS_IOU)),
        mean_iou=float(np.mean(ious[valid])),
        cle=float(np.mean(errors[valid])),
        num_frames=int(len(gt)),
        num_excluded=int(np.count_nonzero(~valid)),
        norm_errors=norm_errors,
        norm_precision=norm_curve,
        norm_precision20=float(np.mean(norm_errors[valid] <= NORM_PRECISION_AT)),
        norm_precision_auc=float(np.mean(norm_curve)),
        attributes=tuple(attributes),
        success_thresholds=np.asarray(success_thresholds, dtype=np.float64).copy(),
        precision_thresholds=np.asarray(precision_thresholds, dtype=np.float64).copy(),
        norm_precision_thresholds=np.asarray(norm_precision_thresholds, dtype=np.float64).copy(),
    )


def aggregate(results: Iterable[SequenceMetrics]) -> AggregateMetrics:
    """Average per-sequence metrics over a benchmark (each sequence weighs the same).

    Args:
        results: Per-sequence metrics, all on the same thresholds.

    Returns:
        The benchmark's :class:`AggregateMetrics`.

    Raises:
        ValueError: if ``results`` is empty or the thresholds differ.
    """
    results = list(results)
    if not results:
        raise ValueError("aggregate: no sequences")
    first = results[0]
    for r in results[1:]:
        if not (np.array_equal(r.success_thresholds, first.success_thresholds)
                and np.array_equal(r.precision_thresholds, first.precision_thresholds)
                and np.array_equal(r.norm_precision_thresholds, first.norm_precision_thresholds)):
            raise ValueError(f"aggregate: sequence {r.name!r} uses different thresholds")

    def mean_of(attr: str) -> float:
        return float(np.mean([getattr(r, attr) for r in results]))

    success = np.mean([r.success for r in results], axis=0)
    norm = np.mean([r.norm_precision for r in results], axis=0)
    return AggregateMetrics(
        success=success,
        precision=np.mean([r.precision for r in results], axis=0),
        auc=success_auc(success),
        precision20=mean_of("precision20"),
        success_rate=mean_of("success_rate"),
        mean_iou=mean_of("mean_iou"),
        cle=mean_of("cle"),
        num_sequences=len(results),
        num_frames=sum(r.num_frames for r in results),
        num_excluded=sum(r.num_excluded for r in results),
        success_thresholds=first.success_thresholds.copy(),
        precision_thresholds=first.precision_thresholds.copy(),
        norm_precision=norm,
        norm_precision20=mean_of("norm_precision20"),
        norm_precision_auc=float(np.mean(norm)),
        norm_precision_thresholds=first.norm_precision_thresholds.copy(),
    )


def aggregate_by_attribute(results: Iterable[SequenceMetrics]) -> dict[str, AggregateMetrics]:
    """Per-attribute breakdown: :func:`aggregate` over the sequences carrying each tag.

    Attributes are per sequence (the synthetic clips' tags, or an attributes
    file for real data), so a sequence counts fully in every attribute it has.

    Args:
        results: Per-sequence metrics with their ``attributes``.

    Returns:
        ``{"all": every sequence, tag: sequences with that tag, ...}``, tags sorted;
        a tag no sequence carries is absent.
    """
    results = list(results)
    out = {"all": aggregate(results)}
    for tag in sorted({t for r in results for t in r.attributes}):
        out[tag] = aggregate([r for r in results if tag in r.attributes])
    return out


def paired_bootstrap(a: np.ndarray, b: np.ndarray, boot: int = 10_000, seed: int = 0) -> dict[str, float]:
    """Mean of ``a - b`` over paired units (clips) with a percentile-bootstrap 95 % interval.

    Two trackers run on the same clips, so the clip is the unit of the test:
    the per-clip differences are resampled with replacement ``boot`` times and
    the 2.5 / 97.5 percentiles of the resampled means bound the mean
    difference. "``a`` beats ``b``" is supported when ``low > 0``.

    Args:
        a: ``[N]`` per-clip scores of the first tracker (e.g. mean IoU or AUC).
        b: ``[N]`` the second tracker's scores on the same clips, same order.
        boot: Bootstrap resamples.
        seed: Seed of the resampling (the interval is reproducible).

    Returns:
        ``mean``, ``low``, ``high``, ``wins`` (clips where ``a > b``) and ``num_sequences``.

    Raises:
        ValueError: if ``a`` and ``b`` differ in shape, are empty or hold NaN.
    """
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    if a.shape != b.shape or a.ndim != 1 or a.size == 0:
        raise ValueError(f"paired_bootstrap needs two equal-length 1-D score arrays, "
                         f"got shapes {a.shape} and {b.shape}")
    diff = a - b
    if np.isnan(diff).any():
        raise ValueError("paired_bootstrap: a per-clip score is NaN; score every clip before comparing")
    rng = np.random.default_rng(seed)
    means = diff[rng.integers(0, diff.size, (boot, diff.size))].mean(axis=1)
    low, high = np.percentile(means, [2.5, 97.5])
    return {"mean": float(diff.mean()), "low": float(low), "high": float(high), "wins": int((diff > 0).sum()),
            "num_sequences": int(diff.size)}


# ----------------------------------------------------------------------------- GOT-10k protocol


def clip_to_image(boxes: np.ndarray, image_size: tuple[int, int]) -> np.ndarray:
    """Clip boxes to the image as the GOT-10k toolkit's ``rect_iou(..., bound)`` does.

    ``x`` and ``y`` are clipped first, then the size to what is left of the
    image from the *clipped* corner, so a box reaching past the left / top
    border moves inside keeping its size (module docstring).

    Args:
        boxes: ``[..., 4]`` ``(x, y, w, h)``.
        image_size: ``(W, H)`` in pixels.

    Returns:
        ``[..., 4]`` float64 clipped boxes (a new array; ``boxes`` is left alone,
        where the toolkit clips its arguments in place).
    """
    width, height = float(image_size[0]), float(image_size[1])
    out = np.array(boxes, dtype=np.float64)  # a copy
    out[..., 0] = np.clip(out[..., 0], 0.0, width)
    out[..., 1] = np.clip(out[..., 1], 0.0, height)
    out[..., 2] = np.clip(out[..., 2], 0.0, width - out[..., 0])
    out[..., 3] = np.clip(out[..., 3], 0.0, height - out[..., 1])
    return out


def got10k_ious(pred: np.ndarray, gt: np.ndarray, image_size: tuple[int, int]) -> np.ndarray:
    """IoU of boxes after :func:`clip_to_image` on both, in ``[0, 1]`` (``rect_iou`` with a bound).

    Args:
        pred: ``[..., 4]`` predicted ``(x, y, w, h)``.
        gt: ``[..., 4]`` ground truth (broadcast against ``pred``).
        image_size: ``(W, H)``.

    Returns:
        ``[...]`` IoUs; 0 where both clipped boxes are empty.
    """
    return np.clip(iou_xywh(clip_to_image(pred, image_size), clip_to_image(gt, image_size)), 0.0, 1.0)


def _got10k_rates(ious: np.ndarray) -> tuple[float, float, float]:
    """``(AO, SR@0.5, SR@0.75)`` of pooled IoUs; NaN for no frame (the toolkit's mean of nothing)."""
    if ious.size == 0:
        return float("nan"), float("nan"), float("nan")
    return float(np.mean(ious)), float(np.mean(ious > 0.5)), float(np.mean(ious > 0.75))


@dataclass
class Got10kSequenceMetrics:
    """The GOT-10k protocol on one sequence (``ExperimentGOT10k``'s ``seq_wise`` entry, plus SR@0.75).

    Attributes:
        name: Sequence name.
        ious: ``[N]`` IoU of every counted frame (frames ``1 … T−1`` with a
            target), run after run when several runs are scored.
        ao: Mean of ``ious`` (NaN if no frame counts).
        sr50: Fraction of ``ious`` strictly above 0.5.
        sr75: Fraction of ``ious`` strictly above 0.75.
        num_frames: Frames in the sequence (frame 0 included).
        num_excluded: Frames ``1 … T−1`` left out because the target is absent (per run).
        num_runs: Runs pooled (1 for siamtrack's runner; the toolkit's repetitions otherwise).
        image_size: ``(W, H)`` the boxes were clipped to.
    """

    name: str
    ious: np.ndarray
    ao: float
    sr50: float
    sr75: float
    num_frames: int
    num_excluded: int
    num_runs: int
    image_size: tuple[int, int]

    def to_dict(self) -> dict:
        """Plain-Python view (lists and floats), ready for JSON."""
        d = _plain(asdict(self))
        d["image_size"] = list(self.image_size)
        return d


@dataclass
class Got10kMetrics:
    """The GOT-10k protocol over a benchmark: every counted frame of every sequence pooled.

    Attributes:
        ao: Average overlap: mean IoU over all counted frames.
        sr50: Success rate at 0.5: fraction of those frames with IoU > 0.5.
        sr75: Success rate at 0.75: fraction with IoU > 0.75.
        success: ``[101]`` fraction with IoU > each of :data:`GOT10K_THRESHOLDS`.
        thresholds: ``[101]`` the thresholds.
        num_sequences: Sequences pooled.
        num_frames: Frames counted (pooled IoUs).
        num_excluded: Frames after frame 0 left out because the target is absent.
        speed_fps: The toolkit's speed, ``mean(1 / t)`` over per-frame times
            ``t > 0`` (NaN when no per-frame times were given, as for siamtrack's
            runner, whose FPS column is frames / total time instead).
    """

    ao: float
    sr50: float
    sr75: float
    success: np.ndarray
    thresholds: np.ndarray
    num_sequences: int
    num_frames: int
    num_excluded: int
    speed_fps: float = float("nan")

    def to_dict(self) -> dict:
        """Plain-Python view (lists and floats), ready for JSON."""
        return _plain(asdict(self))


def evaluate_got10k_sequence(pred: np.ndarray, gt: np.ndarray, image_size: tuple[int, int],
                             name: str = "") -> Got10kSequenceMetrics:
    """The GOT-10k protocol (module docstring) on one sequence.

    Args:
        pred: ``[T, 4]`` predicted ``(x, y, w, h)``, or ``[R, T, 4]`` for ``R``
            runs of the same sequence (pooled, as the toolkit pools repetitions);
            frame 0 is ignored.
        gt: ``[T, 4]`` ground truth; absent rows (NaN or empty box, see
            :func:`target_present`) are left out. Frame 0 must hold the target.
        image_size: ``(W, H)`` the boxes are clipped to.
        name: Sequence name to carry along.

    Returns:
        The sequence's :class:`Got10kSequenceMetrics`.

    Raises:
        ValueError: on mismatched shapes, a bad ``image_size``, frame 0 without
            a target or non-finite predictions after frame 0.
    """
    runs = np.asarray(pred, dtype=np.float64)
    runs = runs[None] if runs.ndim == 2 else runs
    gt = np.asarray(gt, dtype=np.float64)
    if runs.ndim != 3 or runs.shape[0] == 0:
        raise ValueError(f"pred must be [T, 4] or [R, T, 4], got shape {np.shape(pred)}")
    for run in runs:  # the one-pass checks: shapes, frame 0, finite predictions
        _check_boxes(run, gt)
    width, height = (int(v) for v in image_size)
    if width <= 0 or height <= 0:
        raise ValueError(f"image_size must be (W, H) with W, H > 0, got {tuple(image_size)}")
    present = target_present(gt[1:])
    # Frame 0 dropped; frames without a target left out (the toolkit's cover > 0).
    ious = np.concatenate([got10k_ious(run[1:][present], gt[1:][present], (width, height)) for run in runs])
    ao, sr50, sr75 = _got10k_rates(ious)
    return Got10kSequenceMetrics(name=name, ious=ious, ao=ao, sr50=sr50, sr75=sr75, num_frames=int(len(gt)),
                                 num_excluded=int(np.count_nonzero(~present)), num_runs=int(len(runs)),
                                 image_size=(width, height))


def aggregate_got10k(results: Iterable[Got10kSequenceMetrics],
                     frame_times: Iterable[np.ndarray] | None = None) -> Got10kMetrics:
    """Pool per-sequence GOT-10k IoUs into AO, SR@0.5, SR@0.75 and the 101-point success curve.

    Args:
        results: Per-sequence metrics.
        frame_times: Optional per-sequence ``[T]`` (or ``[T, R]``) per-frame
            tracking times in seconds (the toolkit's ``_time.txt``); NaN and
            non-positive entries are dropped, as the toolkit does.

    Returns:
        The benchmark's :class:`Got10kMetrics`.

    Raises:
        ValueError: if ``results`` is empty.
    """
    results = list(results)
    if not results:
        raise ValueError("aggregate_got10k: no sequences")
    ious = np.concatenate([r.ious for r in results])
    ao, sr50, sr75 = _got10k_rates(ious)
    success = ((ious[:, None] > GOT10K_THRESHOLDS[None, :]).mean(axis=0) if ious.size
               else np.full(len(GOT10K_THRESHOLDS), np.nan))
    speed = float("nan")
    if frame_times is not None:
        times = np.concatenate([np.asarray(t, dtype=np.float64).reshape(-1) for t in frame_times] or [np.zeros(0)])
        times = times[np.isfinite(times) & (times > 0)]
        speed = float(np.mean(1.0 / times)) if times.size else float("nan")
    return Got10kMetrics(ao=ao, sr50=sr50, sr75=sr75, success=success, thresholds=GOT10K_THRESHOLDS.copy(),
                         num_sequences=len(results), num_frames=int(ious.size),
                         num_excluded=sum(r.num_excluded * r.num_runs for r in results), speed_fps=speed)
