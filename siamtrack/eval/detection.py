"""Detection-style metrics: the tracker as a per-frame "is the target here, and where" detector.

Conventions (each frame after the initialisation is one decision):

* The tracker **reports the target present** on a frame when its score is
  ``>= score_threshold`` and its box is non-empty (``w > 0`` and ``h > 0``);
  ``score_threshold = None`` means every frame is reported present (trackers
  without a meaningful confidence).
* The ground truth holds a target when its row is finite with positive size
  (:func:`siamtrack.eval.metrics.target_present`); NaN rows and empty boxes
  are **absent-target frames**.
* Outcomes, with ``IoU`` the continuous IoU and ``iou_threshold`` (0.5):

  ======================  ======================  ===================
  ground truth            reported present        reported absent
  ======================  ======================  ===================
  present, IoU > thr      TP                      FN (missed)
  present, IoU <= thr     FP *and* FN             FN (missed)
                          ("mislocated")
  absent                  FP (false alarm)        TN
  ======================  ======================  ===================

  A mislocated box is both a false detection and a missed target, as in
  object detection: ``precision = TP / reported = TP / (TP + FP)`` and
  ``recall = TP / present = TP / (TP + FN)``, ``F1 = 2PR / (P + R)`` (0 when
  ``P + R = 0``; precision is 1 when nothing is reported, recall 1 when no
  target is ever present).
* The **confusion matrix** is ``[[TP, FN], [FP_alarm, TN]]`` -- rows: target
  present / absent, columns: detected (present frames: reported with IoU >
  thr; absent frames: reported at all) / not detected -- so it sums to the
  number of frames; mislocated frames sit in its FN cell and are also counted
  in ``mislocated`` (they add to FP in precision).
* Frame 0 (the initialisation, which has no score) is left out.
* Over a benchmark, frames of all sequences are **pooled** (detection
  practice), unlike the per-sequence averages of the one-pass curves.
* The **precision–recall curve** sweeps the score threshold over every
  distinct finite score (descending: reported = score ``>=`` threshold);
  ``average_precision`` is the step-wise area ``Σ (R_k − R_{k−1}) · P_k``
  (as scikit-learn's ``average_precision_score``), and ``best_f1`` is the
  highest F1 on the curve with its threshold (VOT long-term's F-score is also
  the maximum over thresholds).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Iterable

import numpy as np

from siamtrack.eval.metrics import target_present
from siamtrack.geometry import iou_xywh

__all__ = ["DetectionSettings", "DetectionCounts", "DetectionMetrics", "frame_outcomes", "detection_counts",
           "detection_metrics", "pr_curve"]


@dataclass(frozen=True)
class DetectionSettings:
    """Thresholds of the detection view.

    Attributes:
        iou_threshold: A reported box detects the target when IoU is strictly above this.
        score_threshold: Reported present when score ``>=`` this; ``None``: always.
    """

    iou_threshold: float = 0.5
    score_threshold: float | None = None


@dataclass
class DetectionCounts:
    """Frame counts at one score threshold (see the module table).

    Attributes:
        tp: Present, reported, IoU > threshold.
        fp: Reported but not a correct detection (``mislocated + false_alarms``).
        fn: Present but not correctly detected (``mislocated + missed``).
        tn: Absent and reported absent.
        mislocated: Present, reported, IoU <= threshold (in both ``fp`` and ``fn``).
        false_alarms: Absent but reported present.
        missed: Present but reported absent.
    """

    tp: int
    fp: int
    fn: int
    tn: int
    mislocated: int
    false_alarms: int
    missed: int

    @property
    def precision(self) -> float:
        """``TP / (TP + FP)``; 1 when nothing is reported."""
        return self.tp / (self.tp + self.fp) if self.tp + self.fp else 1.0

    @property
    def recall(self) -> float:
        """``TP / (TP + FN)``; 1 when no target is present."""
        return self.tp / (self.tp + self.fn) if self.tp + self.fn else 1.0

    @property
    def f1(self) -> float:
        """Harmonic mean of precision and recall (0 when both are 0)."""
        p, r = self.precision, self.recall
        return 2 * p * r / (p + r) if p + r else 0.0

    @property
    def confusion(self) -> list[list[int]]:
        """``[[TP, FN], [false alarms, TN]]``: rows present / absent, columns detected / not."""
        return [[self.tp, self.fn], [self.false_alarms, self.tn]]


def frame_outcomes(pred: np.ndarray, scores: np.ndarray, gt: np.ndarray,
                   iou_threshold: float = 0.5) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per-frame ingredients of the detection counts (frame 0 dropped).

    Args:
        pred: ``[T, 4]`` predicted boxes.
        scores: ``[T]`` scores (frame 0's is ignored).
        gt: ``[T, 4]`` ground truth (absent rows: NaN or empty).

    Returns:
        ``(present, correct, scores, box_ok)``, each ``[T − 1]``: target present in
        the ground truth; IoU > threshold (False where absent); the scores; the
        predicted box is non-empty.
    """
    pred = np.asarray(pred, dtype=np.float64)[1:]
    gt = np.asarray(gt, dtype=np.float64)[1:]
    scores = np.asarray(scores, dtype=np.float64).reshape(-1)[1:]
    if pred.shape != gt.shape or len(scores) != len(gt):
        raise ValueError(f"pred {pred.shape}, gt {gt.shape} and scores {scores.shape} do not match")
    present = target_present(gt)
    correct = np.zeros(len(gt), dtype=bool)
    correct[present] = iou_xywh(pred[present], gt[present]) > iou_threshold
    box_ok = (pred[:, 2] > 0) & (pred[:, 3] > 0)
    return present, correct, scores, box_ok


def detection_counts(present: np.ndarray, correct: np.ndarray, reported: np.ndarray) -> DetectionCounts:
    """Count outcomes from per-frame booleans (all ``[N]``)."""
    present, correct, reported = (np.asarray(a, dtype=bool) for a in (present, correct, reported))
    tp = int(np.sum(present & reported & correct))
    mislocated = int(np.sum(present & reported & ~correct))
    missed = int(np.sum(present & ~reported))
    false_alarms = int(np.sum(~present & reported))
    tn = int(np.sum(~present & ~reported))
    return DetectionCounts(tp=tp, fp=mislocated + false_alarms, fn=mislocated + missed, tn=tn,
                           mislocated=mislocated, false_alarms=false_alarms, missed=missed)


def pr_curve(present: np.ndarray, correct: np.ndarray, scores: np.ndarray,
             box_ok: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Precision and recall at every distinct finite score, highest first.

    Args:
        present: ``[N]`` target present.
        correct: ``[N]`` IoU above the threshold.
        scores: ``[N]`` scores.
        box_ok: ``[N]`` predicted box non-empty (default all True).

    Returns:
        ``(thresholds [K], precision [K], recall [K])``; reported = score >= threshold.
    """
    present, correct = np.asarray(present, bool), np.asarray(correct, bool)
    scores = np.asarray(scores, dtype=np.float64)
    box_ok = np.ones_like(present) if box_ok is None else np.asarray(box_ok, bool)
    candidates = np.isfinite(scores) & box_ok  # can ever be reported
    thresholds = np.unique(scores[candidates])[::-1]
    if thresholds.size == 0:
        return np.zeros(0), np.zeros(0), np.zeros(0)
    order = np.argsort(-scores[candidates], kind="stable")
    s = scores[candidates][order]
    tp_frame = (present & correct)[candidates][order]
    # Cumulate over frames sorted by score; a threshold keeps every frame with score >= it,
    # i.e. up to the last occurrence of that score.
    tp_cum = np.cumsum(tp_frame)
    last = np.searchsorted(-s, -thresholds, side="right") - 1
    reported = last + 1
    tp = tp_cum[last]
    num_present = int(present.sum())
    precision = tp / reported
    recall = tp / num_present if num_present else np.ones_like(precision, dtype=np.float64)
    return thresholds, precision.astype(np.float64), np.asarray(recall, dtype=np.float64)


@dataclass
class DetectionMetrics:
    """Detection view of one tracker (pooled over its sequences).

    Attributes:
        iou_threshold: IoU a detection must exceed.
        score_threshold: Score threshold of ``counts`` (``None``: all reported).
        counts: Outcomes at ``score_threshold``.
        precision: ``counts.precision``.
        recall: ``counts.recall``.
        f1: ``counts.f1``.
        confusion: ``counts.confusion``.
        thresholds: ``[K]`` score thresholds of the PR curve, descending.
        pr_precision: ``[K]`` precision at each threshold.
        pr_recall: ``[K]`` recall at each threshold.
        average_precision: Step-wise area under the PR curve.
        best_f1: Highest F1 on the PR curve.
        best_threshold: Score threshold that gives ``best_f1`` (NaN if no curve).
        num_frames: Frames judged (frame 0 of each sequence left out).
        num_absent: Of which absent-target frames.
    """

    iou_threshold: float
    score_threshold: float | None
    counts: DetectionCounts
    precision: float
    recall: float
    f1: float
    confusion: list[list[int]]
    thresholds: np.ndarray
    pr_precision: np.ndarray
    pr_recall: np.ndarray
    average_precision: float
    best_f1: float
    best_threshold: float
    num_frames: int
    num_absent: int

    def to_dict(self) -> dict:
        """Plain-Python view (lists and floats), ready for JSON."""
        d = asdict(self)
        for k in ("thresholds", "pr_precision", "pr_recall"):
            d[k] = getattr(self, k).tolist()
        return d


def detection_metrics(runs: Iterable[tuple[np.ndarray, np.ndarray, np.ndarray]],
                      settings: DetectionSettings = DetectionSettings()) -> DetectionMetrics:
    """Detection metrics of one tracker over sequences (frames pooled).

    Args:
        runs: ``(pred [T, 4], scores [T], gt [T, 4])`` per sequence.
        settings: IoU and score thresholds.

    Returns:
        The :class:`DetectionMetrics`.
    """
    parts = [frame_outcomes(p, s, g, settings.iou_threshold) for p, s, g in runs]
    if not parts:
        raise ValueError("detection_metrics: no sequences")
    present, correct, scores, box_ok = (np.concatenate(x) for x in zip(*parts))
    if settings.score_threshold is None:
        reported = box_ok.copy()
    else:
        with np.errstate(invalid="ignore"):
            reported = box_ok & (scores >= settings.score_threshold)  # NaN score: not reported
    counts = detection_counts(present, correct, reported)
    thresholds, prec, rec = pr_curve(present, correct, scores, box_ok)
    if thresholds.size:
        f1s = np.where(prec + rec > 0, 2 * prec * rec / np.where(prec + rec > 0, prec + rec, 1), 0.0)
        best = int(np.argmax(f1s))
        ap = float(np.sum(np.diff(np.concatenate([[0.0], rec])) * prec))
        best_f1, best_thr = float(f1s[best]), float(thresholds[best])
    else:
        ap, best_f1, best_thr = 0.0, 0.0, float("nan")
    return DetectionMetrics(
        iou_threshold=float(settings.iou_threshold),
        score_threshold=None if settings.score_threshold is None else float(settings.score_threshold),
        counts=counts, precision=counts.precision, recall=counts.recall, f1=counts.f1,
        confusion=counts.confusion, thresholds=thresholds, pr_precision=prec, pr_recall=rec,
        average_precision=ap, best_f1=best_f1, best_threshold=best_thr,
        num_frames=int(len(present)), num_absent=int(np.sum(~present)),
    )
