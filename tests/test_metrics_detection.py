"""Detection-style metrics, normalised precision, absent targets and per-attribute breakdown, by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest

from siamtrack.eval.detection import DetectionSettings, detection_metrics, pr_curve
from siamtrack.eval.metrics import (NORM_PRECISION_THRESHOLDS, aggregate_by_attribute, evaluate_sequence,
                                    normalized_center_error, target_present)

G = (0.0, 0.0, 10.0, 10.0)


def detection_run() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Seven frames: 0 = init; 1–4 target present; 5 NaN ground truth, 6 empty box (both absent).

    frame  IoU   score   at score >= 0.5
      1    1     0.9     TP
      2    1/3   0.8     mislocated (FP and FN)
      3    1     0.3     missed (FN)
      4    1     0.6     TP
      5    -     0.7     false alarm (FP)
      6    -     0.2     TN
    """
    gt = np.array([G, G, G, G, G, [np.nan] * 4, (5, 5, 0, 0)], float)
    pred = np.array([G, G, (5, 0, 10, 10), G, G, G, G], float)
    scores = np.array([np.nan, .9, .8, .3, .6, .7, .2])
    return pred, scores, gt


def test_counts_f1_confusion_at_threshold():
    m = detection_metrics([detection_run()], DetectionSettings(iou_threshold=0.5, score_threshold=0.5))
    c = m.counts
    assert (c.tp, c.mislocated, c.missed, c.false_alarms, c.tn) == (2, 1, 1, 1, 1)
    assert (c.fp, c.fn) == (2, 2)
    # P = 2 / (2 + 2) = .5, R = 2 / (2 + 2) = .5, F1 = .5
    assert (m.precision, m.recall, m.f1) == pytest.approx((.5, .5, .5))
    assert m.confusion == [[2, 2], [1, 1]] and sum(map(sum, m.confusion)) == 6 == m.num_frames
    assert m.num_absent == 2


def test_no_score_threshold_reports_every_frame():
    m = detection_metrics([detection_run()], DetectionSettings(score_threshold=None))
    c = m.counts
    assert (c.tp, c.mislocated, c.missed, c.false_alarms, c.tn) == (3, 1, 0, 2, 0)
    # P = 3/6, R = 3/4 → F1 = 2 · .5 · .75 / 1.25 = .6
    assert (m.precision, m.recall, m.f1) == pytest.approx((.5, .75, .6))


def test_pr_curve_ap_and_best_f1_by_hand():
    m = detection_metrics([detection_run()])
    # Sorted by score: .9 TP, .8 mislocated, .7 alarm, .6 TP, .3 TP, .2 alarm; 4 targets present.
    np.testing.assert_allclose(m.thresholds, [.9, .8, .7, .6, .3, .2])
    np.testing.assert_allclose(m.pr_precision, [1, 1 / 2, 1 / 3, 2 / 4, 3 / 5, 3 / 6])
    np.testing.assert_allclose(m.pr_recall, [.25, .25, .25, .5, .75, .75])
    # AP = Σ ΔR · P = .25·1 + .25·.5 + .25·.6 = .525
    assert m.average_precision == pytest.approx(.525)
    # F1 along the curve: .4, 1/3, 2/7, .5, 2/3, .6 → best 2/3 at threshold .3
    assert m.best_f1 == pytest.approx(2 / 3) and m.best_threshold == pytest.approx(.3)


def test_pr_curve_groups_tied_scores_and_pools_sequences():
    present = np.array([True, True, True])
    correct = np.array([True, False, True])
    thr, prec, rec = pr_curve(present, correct, np.array([.5, .5, .1]))
    np.testing.assert_allclose(thr, [.5, .1])
    np.testing.assert_allclose(prec, [1 / 2, 2 / 3])
    np.testing.assert_allclose(rec, [1 / 3, 2 / 3])
    # Two copies of the run pool their frames: same ratios, twice the counts.
    one = detection_metrics([detection_run()], DetectionSettings(score_threshold=.5))
    two = detection_metrics([detection_run(), detection_run()], DetectionSettings(score_threshold=.5))
    assert two.counts.tp == 2 * one.counts.tp and two.f1 == pytest.approx(one.f1)


def test_degenerate_cases():
    # Nothing reported: precision 1 by convention, recall 0, F1 0.
    pred, scores, gt = detection_run()
    m = detection_metrics([(pred, scores, gt)], DetectionSettings(score_threshold=5.0))
    assert (m.precision, m.recall, m.f1) == (1.0, 0.0, 0.0)
    # An empty predicted box means "absent" even without a score threshold.
    pred[1, 2] = 0
    m = detection_metrics([(pred, scores, gt)])
    assert m.counts.missed == 1


def test_target_present_and_empty_ground_truth_excluded():
    gt = np.array([G, G, (1, 1, 0, 5), (1, 1, 5, -1), [np.nan] * 4], float)
    assert target_present(gt).tolist() == [True, True, False, False, False]
    pred = np.array([G, (5, 0, 10, 10), (0, 0, 3, 3), (0, 0, 3, 3), (0, 0, 3, 3)], float)
    m = evaluate_sequence(pred, gt)
    assert (m.num_frames, m.num_excluded) == (5, 3)
    assert m.mean_iou == pytest.approx((1 + 1 / 3) / 2)
    with pytest.raises(ValueError, match="frame 0"):
        evaluate_sequence(pred, gt[[2, 0, 1, 3, 4]])


def test_normalised_precision_by_hand():
    gt = np.tile((0.0, 0.0, 10.0, 20.0), (3, 1))
    pred = np.array([(0, 0, 10, 20), (3, 4, 10, 20), (1, 2, 10, 20)], float)
    # errors in target sizes: 0; hypot(3/10, 4/20) = sqrt(.13) = .3606; hypot(.1, .1) = .1414
    np.testing.assert_allclose(normalized_center_error(pred, gt), [0, math.sqrt(.13), math.sqrt(.02)])
    m = evaluate_sequence(pred, gt)
    assert m.norm_precision20 == pytest.approx(2 / 3)     # .1414 <= .2 < .3606
    assert m.precision20 == 1.0                           # 5 px and 2.2 px are within 20 px
    assert len(NORM_PRECISION_THRESHOLDS) == 51 and NORM_PRECISION_THRESHOLDS[-1] == .5
    # Curve counts over the 51 thresholds t = k/100: frame 0 passes all 51, .1414 passes t >= .15
    # (36), .3606 passes t >= .37 (14) → AUC = (51 + 36 + 14) / 3 / 51 = 101/153.
    assert m.norm_precision_auc == pytest.approx(101 / 153)
    np.testing.assert_allclose(m.norm_precision[[14, 15, 36, 37]], [1 / 3, 2 / 3, 2 / 3, 1])


def test_aggregate_by_attribute():
    gt = np.tile(G, (2, 1))
    a = evaluate_sequence(np.array([G, G]), gt, "a", attributes=("occlusion",))                    # AUC 20/21
    b = evaluate_sequence(np.array([G, (0, 0, 10, 5)]), gt, "b", attributes=("occlusion", "fast_motion"))
    c = evaluate_sequence(np.array([G, (50, 50, 10, 10)]), gt, "c")                               # AUC 10/21
    by = aggregate_by_attribute([a, b, c])
    assert list(by) == ["all", "fast_motion", "occlusion"]
    assert by["all"].num_sequences == 3 and by["occlusion"].num_sequences == 2
    # b: IoUs 1, .5 → (20 + 10) / 2 / 21 = 15/21
    assert by["occlusion"].auc == pytest.approx((20 / 21 + 15 / 21) / 2)
    assert by["fast_motion"].auc == pytest.approx(15 / 21)
    assert by["all"].auc == pytest.approx((20 + 15 + 10) / 3 / 21)
