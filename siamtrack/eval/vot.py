"""VOT supervised (reset-based) protocol: accuracy, robustness and EAO, numpy only.

Protocol (VOT2013–2019 short-term "baseline" experiment, as the VOT toolkit
and pysot run it), for one sequence:

1. initialise the tracker on frame 0 with the ground truth;
2. on every later frame compare the prediction with the ground truth: an
   overlap ``<= 0`` (``failure_overlap``) is a **failure**; the tracker is
   re-initialised with the ground truth ``skip = 5`` frames later (frames
   ``f + 1 … f + skip − 1`` are not tracked). If the ground truth of the
   re-initialisation frame is absent, the next frame with a target is used.
3. **accuracy** = mean overlap over tracked frames, leaving out the
   ``burnin = 10`` frames that start at every (re)initialisation -- the
   initialisation frame itself and the 9 after it, as ``range(i, i + burnin)``
   in the VOT toolkit -- and the failure frames (their output is the failure
   code, not a box);
4. **robustness** = number of failures; ``failures_per_100`` normalises it by
   the sequence length.

Absent targets (ground truth NaN or empty, see
:func:`siamtrack.eval.metrics.target_present`): such a frame is tracked but can
neither fail nor enter accuracy or EAO averages (its overlap is NaN).

Region overlap (``overlap``):

* ``"continuous"`` (default, the number siamtrack reports everywhere): IoU of
  the ``(x, y, w, h)`` rectangles in continuous coordinates, no ``+1``
  (:func:`siamtrack.geometry.iou_xywh`), no clipping to the frame;
* ``"pixel_inclusive"``: what the VOT C region code (trax ``region.c``) does
  for rectangles -- the box becomes the pixel columns ``round(x) …
  round(x + w − 1)`` and rows ``round(y) … round(y + h − 1)`` *inclusive*
  (C ``round``: halves away from zero), clipped to the frame
  ``[0, W − 1] × [0, H − 1]``, and overlap is counted in whole pixels. Integer
  boxes inside the frame get the same value both ways; sub-pixel boxes and
  boxes leaving the frame differ (e.g. ``(0, 0, 10, 10)`` vs
  ``(0.4, 0, 10, 10)``: continuous 0.923, pixel-inclusive 1.0).
* ``"pysot"``: pysot's toolkit (``toolkit/utils/region.pyx`` ``vot_overlap``
  on ``region.c``'s ``compute_polygon_overlap``), so EAO equals pysot's
  ``EAOBenchmark`` on the same run. ``vot_overlap`` turns ``(x, y, w, h)``
  into the polygon with corners ``x … x + w``, ``y … y + h`` -- *not*
  ``x + w − 1`` -- and ``region.c`` counts the pixels ``round(x) … round(x + w)``
  inclusive, so an integer box covers ``w + 1`` columns and ``h + 1`` rows
  (:func:`overlap_pysot`: ``(0, 0, 10, 10)`` vs ``(5, 0, 10, 10)`` is
  ``66 / 176 = 0.375``, continuous and pixel-inclusive ``1/3``). Bounds are
  applied as pysot applies them: the bounding boxes, rounded outwards, are cut
  to ``[0, right] × [0, bottom]`` and the pixels counted inside that canvas;
  a pair whose cut boxes only touch (or are disjoint on one axis) has overlap
  0 without counting. The protocol uses pysot's three call sites: failure
  when ``vot_overlap(box, gt polygon x … x + w − 1, (W, H))`` is not ``> 0``
  (``tools/test.py`` turns a rectangle ground truth into that polygon), and
  the recorded overlaps -- accuracy and EAO -- are ``vot_overlap(box, gt,
  (W − 1, H − 1))`` (``EAOBenchmark``'s bounds; pysot's accuracy benchmark
  passes ``(W, H)`` instead, which differs only for boxes reaching column
  ``W − 1`` / row ``H − 1``, and pools frames over sequences where siamtrack
  averages per sequence). Overlaps are C floats (float32), as there. EAO then
  follows ``EAOBenchmark`` too: a failure less than ``skip`` frames before the
  end of its sequence is not zero-padded past that end, ``Φ(L)`` exists only
  up to the longest sequence (0 where no fragment reaches, NaN never) and is
  stored as float32.

**EAO** (expected average overlap, Kristan et al., VOT2015; as pysot's
``EAOBenchmark``): every run is cut into fragments at its (re)initialisation
points; fragment ``k`` holds overlaps ``o_0 … o_{n−1}`` from its
initialisation frame (``o_0``, ignored) to its failure frame (overlap 0) or the
end of the sequence. For a length ``L >= 2`` the fragment's average overlap is
``mean(o_1 … o_{L−1})``, where a fragment that ended in a failure is padded
with zeros beyond its end and one that reached the end of its sequence
contributes only while ``L <= n``. ``Φ(L)`` is the mean of those values over
all fragments of all sequences (each fragment weighs the same; absent-target
frames are left out of a fragment's mean), ``Φ(1) = 1``, and EAO is the mean of
``Φ(L)`` over ``L ∈ [low, high]`` (lengths where no fragment contributes are
skipped). VOT2016 used ``[108, 371]``, VOT2017/18 ``[100, 356]``;
:func:`auto_eao_range` picks a range from the benchmark's sequence lengths the
way the VOT toolkit does (half the probability mass of a kernel density
estimate, around its mode), which is what short synthetic clips need.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Iterable, Literal, Sequence as Seq

import numpy as np

from siamtrack.data.sequence import Sequence
from siamtrack.eval.metrics import target_present
from siamtrack.geometry import iou_xywh
from siamtrack.runtime.loop import run_tracker

__all__ = [
    "SKIPPED", "INITIALISED", "FAILED", "TRACKED",
    "VotSettings", "VotRun", "VotSequenceMetrics", "VotAggregate",
    "overlap_pixel_inclusive", "overlap_pysot", "region_overlap", "run_vot_sequence", "vot_sequence_metrics",
    "fragments", "expected_overlap_curve", "expected_average_overlap", "auto_eao_range",
    "aggregate_vot", "accuracy_mask", "VotBenchmark", "score_vot",
]

#: Per-frame states of a supervised run. 0–2 are the codes of VOT trajectory files.
SKIPPED, INITIALISED, FAILED, TRACKED = 0, 1, 2, 3

#: Region-overlap conventions (module docstring).
OVERLAP_MODES = ("continuous", "pixel_inclusive", "pysot")


@dataclass(frozen=True)
class VotSettings:
    """Parameters of the supervised protocol.

    Attributes:
        skip: Re-initialise this many frames after a failure (VOT: 5).
        burnin: Frames left out of accuracy from each (re)initialisation on,
            the initialisation frame included (VOT: 10).
        overlap: ``"continuous"``, ``"pixel_inclusive"`` or ``"pysot"`` (module docstring).
        eao_range: ``(low, high)`` sequence lengths, inclusive, or ``None`` for
            :func:`auto_eao_range` over the benchmark's lengths.
        failure_overlap: A frame fails when its overlap is ``<=`` this (VOT: 0).
    """

    skip: int = 5
    burnin: int = 10
    overlap: Literal["continuous", "pixel_inclusive", "pysot"] = "continuous"
    eao_range: tuple[int, int] | None = None
    failure_overlap: float = 0.0

    def __post_init__(self) -> None:
        if self.skip < 1:
            raise ValueError(f"skip must be >= 1, got {self.skip}")
        if self.burnin < 0:
            raise ValueError(f"burnin must be >= 0, got {self.burnin}")
        if self.overlap not in OVERLAP_MODES:
            raise ValueError(f"overlap must be one of {OVERLAP_MODES} (vot.overlap), got {self.overlap!r}")
        if self.eao_range is not None:
            low, high = self.eao_range
            if not 1 <= low <= high:
                raise ValueError(f"eao_range must be (low, high) with 1 <= low <= high, got {self.eao_range}")
            object.__setattr__(self, "eao_range", (int(low), int(high)))


def _c_round(v: np.ndarray) -> np.ndarray:
    # C's round() sends halves away from zero; numpy's np.round sends them to even.
    return np.sign(v) * np.floor(np.abs(v) + 0.5)


def overlap_pixel_inclusive(a: np.ndarray, b: np.ndarray, bounds: tuple[int, int] | None = None) -> np.ndarray:
    """Rectangle overlap as the VOT C code counts it (inclusive pixel spans).

    Args:
        a: ``[..., 4]`` ``(x, y, w, h)`` boxes.
        b: ``[..., 4]`` boxes (broadcast against ``a``).
        bounds: ``(width, height)`` of the frame: spans are clipped to
            ``[0, width − 1] × [0, height − 1]``; ``None`` clips nothing.

    Returns:
        ``[...]`` overlap in ``[0, 1]``; 0 where the union is empty.
    """
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)

    def spans(box: np.ndarray) -> tuple[np.ndarray, ...]:
        x0, y0 = _c_round(box[..., 0]), _c_round(box[..., 1])
        x1, y1 = _c_round(box[..., 0] + box[..., 2] - 1), _c_round(box[..., 1] + box[..., 3] - 1)
        if bounds is not None:
            x0, x1 = np.clip(x0, 0, bounds[0] - 1), np.clip(x1, 0, bounds[0] - 1)
            y0, y1 = np.clip(y0, 0, bounds[1] - 1), np.clip(y1, 0, bounds[1] - 1)
        return x0, y0, x1, y1

    ax0, ay0, ax1, ay1 = spans(a)
    bx0, by0, bx1, by1 = spans(b)
    area_a = np.clip(ax1 - ax0 + 1, 0, None) * np.clip(ay1 - ay0 + 1, 0, None)
    area_b = np.clip(bx1 - bx0 + 1, 0, None) * np.clip(by1 - by0 + 1, 0, None)
    inter = (np.clip(np.minimum(ax1, bx1) - np.maximum(ax0, bx0) + 1, 0, None)
             * np.clip(np.minimum(ay1, by1) - np.maximum(ay0, by0) + 1, 0, None))
    union = area_a + area_b - inter
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(union > 0, inter / np.where(union > 0, union, 1.0), 0.0)


def overlap_pysot(a: np.ndarray, b: np.ndarray, bounds: tuple[float, float] | None = None) -> np.ndarray:
    """Rectangle overlap as pysot's toolkit computes it (``vot_overlap`` on trax ``region.c``).

    The steps of ``compute_polygon_overlap`` for two axis-aligned rectangles,
    in C ``float`` arithmetic: each box's polygon has corners ``x``, ``x + w``
    (``y``, ``y + h``); its bounds are rounded outwards (floor / ceil) and cut
    to ``[0, right] × [0, bottom]``; the overlap is 0 outright when a cut box's
    area is under ``1e-10`` of the other's or the two cut boxes do not overlap
    with positive area; otherwise both polygons are rasterised on the canvas
    spanning the two cut boxes -- corners rounded (halves away from zero),
    pixels ``round(x) … round(x + w)`` inclusive, clipped to the canvas -- and
    the overlap is ``|A ∩ B| / |A ∪ B|`` in pixels, a float32 division.

    Args:
        a: ``[..., 4]`` ``(x, y, w, h)`` boxes.
        b: ``[..., 4]`` boxes (broadcast against ``a``).
        bounds: ``(right, bottom)``, what pysot passes as ``(width, height)``
            (its benchmarks pass ``(W, H)`` or ``(W − 1, H − 1)``); ``None``: no bounds.

    Returns:
        ``[...]`` float64 holding float32 values in ``[0, 1]`` (NaN where both
        rasterise to nothing past the early exits, as ``region.c`` returns).
    """
    f32 = np.float32
    a, b = np.broadcast_arrays(np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64))
    if bounds is None:
        right, bottom, left, top = f32(np.inf), f32(np.inf), f32(-np.inf), f32(-np.inf)
    else:
        right, bottom, left, top = f32(bounds[0]), f32(bounds[1]), f32(0.0), f32(0.0)

    def polygon(box):
        # vot_overlap's rectangle branch: corners summed in Python (float64), stored as C floats.
        return (box[..., 0].astype(f32), (box[..., 0] + box[..., 2]).astype(f32),
                box[..., 1].astype(f32), (box[..., 1] + box[..., 3]).astype(f32))

    def cut_bounds(x0, x1, y0, y1):
        # compute_bounds -> bounds_round -> bounds_intersection with the frame bounds
        return (np.maximum(np.floor(np.minimum(x0, x1)), left), np.minimum(np.ceil(np.maximum(x0, x1)), right),
                np.maximum(np.floor(np.minimum(y0, y1)), top), np.minimum(np.ceil(np.maximum(y0, y1)), bottom))

    pa, pb = polygon(a), polygon(b)
    (l1, r1, t1, b1), (l2, r2, t2, b2) = cut_bounds(*pa), cut_bounds(*pb)
    ox, oy = np.minimum(l1, l2), np.minimum(t1, t2)  # canvas origin
    width = np.trunc(np.maximum(r1, r2) - ox).astype(np.int64) + 1  # C (int) cast truncates
    height = np.trunc(np.maximum(b1, b2) - oy).astype(np.int64) + 1
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        area1 = ((r1 - l1) * (b1 - t1)).astype(np.float64)  # float products, kept in double
        area2 = ((r2 - l2) * (b2 - t2)).astype(np.float64)
        zero = (area1 / area2 < 1e-10) | (area2 / area1 < 1e-10) | (width < 1) | (height < 1)
        # bounds_overlap(b1, b2) == 0: the cut boxes share no area (MAX(0, ·) keeps NaN, which passes)
        inter_b = (np.minimum(r1, r2) - np.maximum(l1, l2)) * (np.minimum(b1, b2) - np.maximum(t1, t2))
        ratio = inter_b / ((r1 - l1) * (b1 - t1) + (r2 - l2) * (b2 - t2) - inter_b)
        zero |= np.where(f32(0.0) > ratio, f32(0.0), ratio) == 0

        def pixels(x0, x1, y0, y1):
            # rasterize_polygon: rounded corners relative to the canvas; a row y0' … y1' gets the
            # columns between the two vertical edges' nodes, both inclusive, clipped to the canvas.
            # offset in float, rounded in double as C round() does (float32 "+ 0.5" could round up)
            cx0, cx1 = (_c_round((v - ox).astype(f32).astype(np.float64)) for v in (x0, x1))
            cy0, cy1 = (_c_round((v - oy).astype(f32).astype(np.float64)) for v in (y0, y1))
            lo_x, hi_x = np.minimum(cx0, cx1), np.maximum(cx0, cx1)
            lo_y, hi_y = np.minimum(cy0, cy1), np.maximum(cy0, cy1)
            cols = (np.maximum(lo_x, 0), np.minimum(hi_x, width - 1))
            rows = (np.maximum(lo_y, 0), np.minimum(hi_y, height - 1))
            # equal nodes (zero width) fill nothing; a flat polygon (zero height) has no nodes at all
            empty = (lo_x == hi_x) | (lo_y == hi_y) | (lo_x >= width) | (hi_x < 0) | (rows[0] > rows[1])
            return cols, rows, empty

        (ca, ra, ea), (cb, rb, eb) = pixels(*pa), pixels(*pb)
        n_a = np.where(ea, 0, (ca[1] - ca[0] + 1) * (ra[1] - ra[0] + 1))
        n_b = np.where(eb, 0, (cb[1] - cb[0] + 1) * (rb[1] - rb[0] + 1))
        shared = (np.clip(np.minimum(ca[1], cb[1]) - np.maximum(ca[0], cb[0]) + 1, 0, None)
                  * np.clip(np.minimum(ra[1], rb[1]) - np.maximum(ra[0], rb[0]) + 1, 0, None))
        shared = np.where(ea | eb, 0, shared)
        value = shared.astype(f32) / (n_a + n_b - shared).astype(f32)
    return np.where(zero, 0.0, value).astype(np.float64)


def region_overlap(pred: np.ndarray, gt: np.ndarray, mode: str = "continuous",
                   bounds: tuple[int, int] | None = None) -> np.ndarray:
    """Overlap of boxes under the chosen convention.

    Args:
        pred: ``[..., 4]`` predicted boxes.
        gt: ``[..., 4]`` ground-truth boxes.
        mode: ``"continuous"`` (IoU, bounds ignored), ``"pixel_inclusive"`` or
            ``"pysot"`` (:func:`overlap_pysot` with these bounds).
        bounds: ``(width, height)`` of the frame, for ``pixel_inclusive``; the
            ``(right, bottom)`` bounds for ``pysot``.

    Returns:
        ``[...]`` overlaps.
    """
    if mode == "continuous":
        return np.clip(iou_xywh(pred, gt), 0.0, 1.0)  # rounding can exceed 1 by an ulp
    if mode == "pixel_inclusive":
        return overlap_pixel_inclusive(pred, gt, bounds)
    if mode == "pysot":
        return overlap_pysot(pred, gt, bounds)
    raise ValueError(f"unknown overlap mode {mode!r}")


def _frame_overlaps(box: np.ndarray, gt: np.ndarray, mode: str, size: tuple[int, int]) -> tuple[float, float]:
    """``(overlap deciding failure, overlap recorded)`` of one frame of ``size = (W, H)``."""
    if mode != "pysot":
        ov = float(region_overlap(box, gt, mode, size))
        return ov, ov
    width, height = size
    # pysot's tools/test.py: a rectangle ground truth becomes the polygon x … x + w − 1, bounds (W, H);
    # its EAOBenchmark scores the rectangle as it is with bounds (W − 1, H − 1).
    fail = float(overlap_pysot(box, np.asarray(gt, dtype=np.float64) - (0.0, 0.0, 1.0, 1.0), (width, height)))
    return fail, float(overlap_pysot(box, gt, (width - 1, height - 1)))


@dataclass
class VotRun:
    """One supervised run of one tracker on one sequence.

    Attributes:
        name: Sequence name.
        states: ``[T]`` int8 per-frame state (:data:`SKIPPED`, :data:`INITIALISED`,
            :data:`FAILED`, :data:`TRACKED`).
        overlaps: ``[T]`` overlap with the ground truth on tracked frames, 0 on
            failure frames, NaN on initialisation / skipped / absent-target frames.
        boxes: ``[T, 4]`` the tracker's boxes (the ground truth on
            initialisation frames, NaN on skipped frames).
        attributes: Sequence tags, for per-attribute breakdowns.
        seconds: Time spent in ``init`` / ``update``.
    """

    name: str
    states: np.ndarray
    overlaps: np.ndarray
    boxes: np.ndarray | None = None
    attributes: tuple[str, ...] = ()
    seconds: float = 0.0

    def __post_init__(self) -> None:
        self.states = np.asarray(self.states, dtype=np.int8).reshape(-1)
        self.overlaps = np.asarray(self.overlaps, dtype=np.float64).reshape(-1)
        if self.states.shape != self.overlaps.shape or len(self.states) == 0:
            raise ValueError(f"run {self.name!r}: states and overlaps must be [T] with T >= 1, "
                             f"got {self.states.shape} and {self.overlaps.shape}")
        if self.states[0] != INITIALISED:
            raise ValueError(f"run {self.name!r}: frame 0 must be an initialisation")

    @property
    def init_frames(self) -> np.ndarray:
        """``[K]`` indices of the (re)initialisation frames."""
        return np.flatnonzero(self.states == INITIALISED)

    @property
    def failure_frames(self) -> np.ndarray:
        """``[F]`` indices of the failure frames."""
        return np.flatnonzero(self.states == FAILED)


def _next_present(present: np.ndarray, start: int) -> int | None:
    idx = np.flatnonzero(present[start:])
    return int(start + idx[0]) if idx.size else None


def run_vot_sequence(tracker, seq: Sequence, settings: VotSettings = VotSettings()) -> VotRun:
    """Run the supervised protocol (module docstring) on one sequence.

    The same tracker object is re-initialised after each failure (``init`` is
    called again), as the VOT toolkit and pysot do.

    Args:
        tracker: A fresh tracker (``init(frame, box)``, ``update(frame) -> (box, score)``).
        seq: The sequence; frame 0 must hold the target.
        settings: Protocol parameters.

    Returns:
        The :class:`VotRun`.
    """
    gt = seq.boxes
    num = len(seq)
    present = target_present(gt)
    if not present[0]:
        raise ValueError(f"sequence {seq.name!r}: ground truth of frame 0 must be a box with positive size")
    states = np.full(num, SKIPPED, dtype=np.int8)
    overlaps = np.full(num, np.nan)
    boxes = np.full((num, 4), np.nan)
    seconds = 0.0
    start: int | None = 0
    while start is not None:
        failed_at: list[int] = []

        def judge(t: int, frame: np.ndarray, box: np.ndarray, score: float) -> bool:
            """Record frame ``t`` of the fragment; ``True`` (stop) at a failure."""
            if t == start:
                states[t], boxes[t] = INITIALISED, gt[t]
                return False
            if not np.isfinite(box).all():
                raise ValueError(f"sequence {seq.name!r} frame {t}: tracker returned {box.tolist()}")
            boxes[t] = box
            if present[t]:
                fail_ov, ov = _frame_overlaps(box, gt[t], settings.overlap, (frame.shape[1], frame.shape[0]))
                if not fail_ov > settings.failure_overlap:  # "not >": a NaN overlap (pysot) fails, as there
                    states[t], overlaps[t] = FAILED, 0.0
                    failed_at.append(t)
                    return True
                overlaps[t] = ov
            states[t] = TRACKED
            return False

        # One fragment: (re)initialise at `start`, track until a failure stops it or the sequence ends.
        fragment = run_tracker(tracker, (seq.frame(t) for t in range(start, num)), gt[start], judge, start=start,
                               where=f"sequence {seq.name!r} ", partial_on_error=False)
        seconds += fragment.seconds
        if not failed_at or failed_at[0] + settings.skip >= num:
            break
        start = _next_present(present, failed_at[0] + settings.skip)
    return VotRun(name=seq.name, states=states, overlaps=overlaps, boxes=boxes,
                  attributes=tuple(seq.attributes), seconds=seconds)


@dataclass
class VotSequenceMetrics:
    """Accuracy and robustness of one run.

    Attributes:
        name: Sequence name.
        accuracy: Mean overlap over the frames accuracy counts (NaN if none).
        failures: Number of failures.
        failures_per_100: ``100 · failures / num_frames``.
        num_frames: Frames in the sequence.
        num_accuracy_frames: Frames averaged into ``accuracy``.
        attributes: Sequence tags.
    """

    name: str
    accuracy: float
    failures: int
    failures_per_100: float
    num_frames: int
    num_accuracy_frames: int
    attributes: tuple[str, ...] = ()

    def to_dict(self) -> dict:
        """Plain-Python view."""
        d = asdict(self)
        d["attributes"] = list(self.attributes)
        return d


def accuracy_mask(run: VotRun, burnin: int = 10) -> np.ndarray:
    """``[T]`` bool: frames that accuracy averages (tracked, past burn-in, target present)."""
    mask = (run.states == TRACKED) & np.isfinite(run.overlaps)
    for i in run.init_frames:
        mask[i:i + burnin] = False
    return mask


def vot_sequence_metrics(run: VotRun, settings: VotSettings = VotSettings()) -> VotSequenceMetrics:
    """Accuracy (burn-in excluded) and failures of one run.

    Args:
        run: A supervised run.
        settings: Protocol parameters (``burnin`` is used).

    Returns:
        The :class:`VotSequenceMetrics`.
    """
    mask = accuracy_mask(run, settings.burnin)
    failures = int(run.failure_frames.size)
    return VotSequenceMetrics(
        name=run.name,
        accuracy=float(np.mean(run.overlaps[mask])) if mask.any() else float("nan"),
        failures=failures,
        failures_per_100=100.0 * failures / len(run.states),
        num_frames=len(run.states),
        num_accuracy_frames=int(mask.sum()),
        attributes=tuple(run.attributes),
    )


def fragments(run: VotRun) -> list[tuple[np.ndarray, bool]]:
    """Cut a run at its (re)initialisations.

    Returns:
        ``(overlaps, failed)`` per fragment: ``overlaps`` ``[n]`` from the
        initialisation frame (NaN) to the failure frame (0) or the end of the
        sequence; ``failed`` tells which.
    """
    out = []
    for start in run.init_frames:
        fails = run.failure_frames[run.failure_frames > start]
        if fails.size:
            out.append((run.overlaps[start:fails[0] + 1], True))
        else:
            out.append((run.overlaps[start:], False))
    return out


def expected_overlap_curve(runs: Iterable[VotRun], max_length: int | None = None,
                           late_failure_skip: int | None = None) -> np.ndarray:
    """``Φ(L)`` for ``L = 1 … max_length`` (module docstring).

    Args:
        runs: Supervised runs (any number of sequences); every fragment weighs the same.
        max_length: Longest ``L``; default the longest run.
        late_failure_skip: pysot's ``EAOBenchmark`` rule when given (its
            ``skipping``, VOT's 5): a failure at frame ``f`` with
            ``f + skip > T`` (``T`` the sequence length) is zero-padded only to
            the end of its sequence, not beyond; ``None`` pads every failure.

    Returns:
        ``[max_length]`` float64 with ``curve[L − 1] = Φ(L)``; ``Φ(1) = 1``; NaN
        where no fragment contributes.
    """
    runs = list(runs)
    if not runs:
        raise ValueError("expected_overlap_curve: no runs")
    max_length = max_length or max(len(r.states) for r in runs)
    total = np.zeros(max_length)
    count = np.zeros(max_length)
    for run in runs:
        length = len(run.states)
        for start, (ov, failed) in zip(run.init_frames, fragments(run)):
            n = len(ov)
            tail = ov[1:]  # o_1 … o_{n-1}; the initialisation frame carries no overlap
            if failed:     # zeros after the failure: the tracker "stays lost" until L
                pad_to = max_length
                if late_failure_skip is not None and start + n - 1 + late_failure_skip > length:
                    pad_to = length - start  # pysot: a late failure is padded to its sequence's end only
                tail = np.concatenate([tail, np.zeros(max(0, pad_to - n))])
            tail = tail[:max_length - 1]
            valid = np.isfinite(tail)
            # running mean over o_1 … o_{L-1}, absent-target frames left out
            sums = np.cumsum(np.where(valid, tail, 0.0))
            cnts = np.cumsum(valid)
            with np.errstate(invalid="ignore", divide="ignore"):
                means = sums / cnts
            ok = cnts > 0
            idx = np.arange(1, len(tail) + 1)  # tail index j - 1 ↔ L = j + 1 ↔ curve index j
            total[idx[ok]] += means[ok]
            count[idx[ok]] += 1
    with np.errstate(invalid="ignore", divide="ignore"):
        curve = np.where(count > 0, total / np.where(count > 0, count, 1), np.nan)
    curve[0] = 1.0
    return curve


def expected_average_overlap(curve: np.ndarray, eao_range: tuple[int, int]) -> float:
    """Mean of ``Φ(L)`` over ``L ∈ [low, high]`` where it is defined.

    Args:
        curve: ``[M]`` from :func:`expected_overlap_curve` (``curve[L − 1] = Φ(L)``).
        eao_range: ``(low, high)`` inclusive.

    Returns:
        EAO, or NaN if ``Φ`` is undefined on the whole range.
    """
    low, high = eao_range
    part = np.asarray(curve, dtype=np.float64)[low - 1:high]
    part = part[np.isfinite(part)]
    return float(part.mean()) if part.size else float("nan")


def auto_eao_range(lengths: Seq[int], mass: float = 0.5) -> tuple[int, int]:
    """EAO length range from the sequence lengths, as the VOT toolkit picks it.

    A Gaussian kernel density estimate of the lengths (Silverman's bandwidth,
    at least 5 % of the median so equal lengths still give an interval) is
    grown from its mode towards the denser side until it holds ``mass`` of the
    probability; the result is clipped to ``[2, max(lengths)]`` because longer
    ``L`` can only be reached by failed (zero-padded) fragments.

    Args:
        lengths: Sequence lengths in frames.
        mass: Probability mass the interval must hold.

    Returns:
        ``(low, high)`` inclusive.
    """
    lengths = np.asarray(lengths, dtype=np.float64)
    if lengths.size == 0 or lengths.max() < 2:
        raise ValueError("auto_eao_range: need sequences of at least 2 frames")
    std = float(lengths.std(ddof=1)) if lengths.size > 1 else 0.0
    bandwidth = max(1.06 * std * lengths.size ** -0.2, 0.05 * float(np.median(lengths)), 1.0)
    grid = np.arange(1, int(lengths.max() + 4 * bandwidth) + 1, dtype=np.float64)
    pdf = np.exp(-0.5 * ((grid[:, None] - lengths[None, :]) / bandwidth) ** 2).sum(axis=1)
    pdf /= pdf.sum()
    lo = hi = int(np.argmax(pdf))
    acc = pdf[lo]
    while acc < mass and (lo > 0 or hi < len(grid) - 1):
        left = pdf[lo - 1] if lo > 0 else -1.0
        right = pdf[hi + 1] if hi < len(grid) - 1 else -1.0
        if right >= left:
            hi += 1
            acc += pdf[hi]
        else:
            lo -= 1
            acc += pdf[lo]
    top = int(lengths.max())
    low, high = int(grid[lo]), int(grid[hi])
    high = min(high, top)
    low = max(2, min(low, high))
    return low, max(low, high)


@dataclass
class VotAggregate:
    """Supervised-protocol figures of one tracker over a benchmark.

    Attributes:
        accuracy: Mean of the per-sequence accuracies (sequences without any
            accuracy frame left out), so each sequence weighs the same, like
            the one-pass averages.
        failures: Total failures over all sequences.
        failures_per_100: ``100 · failures / frames`` over all sequences.
        eao: Expected average overlap over ``eao_range``.
        eao_range: ``(low, high)`` used.
        eao_curve: ``[M]`` ``Φ(L)`` for ``L = 1 … M``.
        num_sequences: Sequences.
        num_frames: Frames over all sequences.
        overlap: The overlap convention used.
    """

    accuracy: float
    failures: int
    failures_per_100: float
    eao: float
    eao_range: tuple[int, int]
    eao_curve: np.ndarray
    num_sequences: int
    num_frames: int
    overlap: str = "continuous"

    def to_dict(self) -> dict:
        """Plain-Python view (lists and floats), ready for JSON."""
        d = asdict(self)
        d["eao_curve"] = self.eao_curve.tolist()
        d["eao_range"] = list(self.eao_range)
        return d


def aggregate_vot(runs: Iterable[VotRun], settings: VotSettings = VotSettings(),
                  eao_range: tuple[int, int] | None = None) -> VotAggregate:
    """Accuracy, failures and EAO of one tracker over a benchmark.

    Args:
        runs: One supervised run per sequence.
        settings: Protocol parameters.
        eao_range: Overrides ``settings.eao_range``; if both are ``None``,
            :func:`auto_eao_range` over the runs' lengths.

    Returns:
        The :class:`VotAggregate`.
    """
    runs = list(runs)
    if not runs:
        raise ValueError("aggregate_vot: no runs")
    per_seq = [vot_sequence_metrics(r, settings) for r in runs]
    rng = eao_range or settings.eao_range or auto_eao_range([len(r.states) for r in runs])
    longest = max(len(r.states) for r in runs)
    if settings.overlap == "pysot":
        # EAOBenchmark: Φ up to the longest sequence only, 0 where no fragment reaches, stored as float32.
        curve = expected_overlap_curve(runs, max_length=longest, late_failure_skip=settings.skip)
        curve = np.nan_to_num(curve, nan=0.0).astype(np.float32).astype(np.float64)
    else:
        curve = expected_overlap_curve(runs, max_length=max(rng[1], longest))
    accs = [m.accuracy for m in per_seq if math.isfinite(m.accuracy)]
    failures = sum(m.failures for m in per_seq)
    frames = sum(m.num_frames for m in per_seq)
    return VotAggregate(
        accuracy=float(np.mean(accs)) if accs else float("nan"),
        failures=failures,
        failures_per_100=100.0 * failures / frames,
        eao=expected_average_overlap(curve, rng),
        eao_range=(int(rng[0]), int(rng[1])),
        eao_curve=curve,
        num_sequences=len(runs),
        num_frames=frames,
        overlap=settings.overlap,
    )


@dataclass
class VotBenchmark:
    """Supervised runs of one tracker over a benchmark, scored.

    Attributes:
        runs: One run per sequence.
        sequences: Per-sequence accuracy / failures.
        aggregate: Benchmark figures (``"all"`` of ``attributes`` too).
        attributes: ``{"all": ..., tag: ...}`` aggregates over tagged sequences.
        settings: The protocol parameters used.
    """

    runs: list[VotRun]
    sequences: list[VotSequenceMetrics]
    aggregate: VotAggregate
    attributes: dict[str, VotAggregate] = field(default_factory=dict)
    settings: VotSettings = field(default_factory=VotSettings)


def score_vot(runs: Iterable[VotRun], settings: VotSettings = VotSettings()) -> VotBenchmark:
    """Score supervised runs: per sequence, overall and per attribute.

    The EAO range is fixed once from all runs (``settings.eao_range`` or
    :func:`auto_eao_range`) and reused for every attribute subset, so
    per-attribute EAOs are comparable with the overall one.
    """
    runs = list(runs)
    rng = settings.eao_range or auto_eao_range([len(r.states) for r in runs])
    overall = aggregate_vot(runs, settings, rng)
    attrs = {"all": overall}
    for tag in sorted({t for r in runs for t in r.attributes}):
        attrs[tag] = aggregate_vot([r for r in runs if tag in r.attributes], settings, rng)
    return VotBenchmark(runs=runs, sequences=[vot_sequence_metrics(r, settings) for r in runs],
                        aggregate=overall, attributes=attrs, settings=settings)

