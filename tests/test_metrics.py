"""Metrics against hand-computed values: the one-pass (OTB) protocol and the GOT-10k protocol."""

from __future__ import annotations

import math

import numpy as np
import pytest

from siamtrack.eval.metrics import (GOT10K_THRESHOLDS, PRECISION_THRESHOLDS, SUCCESS_THRESHOLDS, aggregate,
                                    aggregate_got10k, center_error, clip_to_image, evaluate_got10k_sequence,
                                    evaluate_sequence, got10k_ious, iou_xywh, paired_bootstrap, precision_curve,
                                    success_auc, success_curve)

GT = (0.0, 0.0, 10.0, 10.0)


@pytest.mark.parametrize("a, b, expected", [
    ((0, 0, 10, 10), (0, 0, 10, 10), 1.0),               # identical
    ((0, 0, 10, 10), (2, 2, 4, 4), 16 / 100),            # nested: inter 4·4 = 16, union 100
    ((0, 0, 10, 10), (20, 20, 5, 5), 0.0),               # disjoint
    ((0, 0, 10, 10), (10, 0, 5, 5), 0.0),                # touching at x = 10: no "+1" pixel overlap
    ((0, 0, 10, 10), (0, 10, 10, 10), 0.0),              # touching at y = 10
    ((0, 0, 10, 10), (5, 5, 10, 10), 25 / 175),          # inter 5·5 = 25, union 100 + 100 − 25
    # a = [0.5, 2.5] × [0.5, 2.5], b = [1.5, 3.5] × [1.0, 4.0]:
    # inter = (2.5 − 1.5)·(2.5 − 1.0) = 1.5, union = 4 + 6 − 1.5 = 8.5 → 3/17.
    ((0.5, 0.5, 2, 2), (1.5, 1.0, 2, 3), 3 / 17),
])
def test_iou_hand_computed(a, b, expected):
    assert iou_xywh(np.array(a, float), np.array(b, float)) == pytest.approx(expected, abs=1e-12)
    assert iou_xywh(np.array(b, float), np.array(a, float)) == pytest.approx(expected, abs=1e-12)


def test_center_error():
    # centres (5, 5) and (8, 9): distance sqrt(3² + 4²) = 5.
    assert center_error(np.array([[0, 0, 10, 10.]]), np.array([[4, 6, 8, 6.]])) == pytest.approx([5.0])


def test_success_curve_is_strictly_greater():
    assert SUCCESS_THRESHOLDS[10] == 0.5 and len(SUCCESS_THRESHOLDS) == 21
    curve = success_curve(np.array([0.5]))
    assert curve[10] == 0.0           # IoU 0.5 is not > 0.5
    assert curve[9] == 1.0            # but is > 0.45
    assert success_curve(np.array([0.0]))[0] == 0.0   # IoU 0 fails even at threshold 0
    assert success_curve(np.array([1.0]))[-1] == 0.0  # nothing is > 1


def test_precision_curve_is_at_most():
    assert PRECISION_THRESHOLDS[20] == 20 and len(PRECISION_THRESHOLDS) == 51
    curve = precision_curve(np.array([20.0]))
    assert curve[20] == 1.0           # error exactly 20 counts at 20 px
    assert curve[19] == 0.0
    # Through boxes: pred shifted by exactly 20 px → precision@20 counts it.
    gt = np.tile(GT, (2, 1))
    pred = gt + [[0, 0, 0, 0], [20, 0, 0, 0]]
    assert evaluate_sequence(pred, gt).precision20 == 1.0
    assert evaluate_sequence(pred + [[0, 0, 0, 0], [1e-9, 0, 0, 0]], gt).precision20 == 0.5


def five_frames() -> tuple[np.ndarray, np.ndarray]:
    """gt always (0, 0, 10, 10); IoUs after frame-0 replacement: 1, 1, 0.5, 1/3, 0."""
    gt = np.tile(GT, (5, 1))
    pred = np.array([
        [50, 50, 10, 10],   # frame 0: garbage, must be replaced by gt → IoU 1, error 0
        [0, 0, 10, 10],     # IoU 1, error 0
        [0, 0, 10, 5],      # inter 50 / union 100 = 0.5; centre (5, 2.5) → error 2.5
        [5, 0, 10, 10],     # inter 50 / union 150 = 1/3; centre (10, 5) → error 5
        [20, 20, 10, 10],   # IoU 0; centre (25, 25) → error sqrt(20² + 20²) = 28.284
    ], dtype=np.float64)
    return pred, gt


def test_five_frame_sequence_by_hand():
    pred, gt = five_frames()
    m = evaluate_sequence(pred, gt, name="five")
    np.testing.assert_allclose(m.ious, [1, 1, 0.5, 1 / 3, 0], atol=1e-12)
    # Success curve at t_k = k/20: IoU 1 beats t_0 … t_19 (20 thresholds), 0.5 beats t_0 … t_9
    # (10), 1/3 beats t_0 … t_6 (7; 0.35 > 1/3), 0 beats none.
    # AUC = mean over 21 thresholds = (20 + 20 + 10 + 7 + 0) / 5 / 21 = 11.4 / 21 = 0.542857…
    assert m.auc == pytest.approx(11.4 / 21)
    expected_curve = np.array([0.8] * 7 + [0.6] * 3 + [0.4] * 10 + [0.0])
    np.testing.assert_allclose(m.success, expected_curve)
    assert m.success_rate == pytest.approx(2 / 5)          # IoU > 0.5: frames 0 and 1
    assert m.mean_iou == pytest.approx((2 + 0.5 + 1 / 3) / 5)
    # CLE = (0 + 0 + 2.5 + 5 + 28.2843) / 5 = 7.15685
    assert m.cle == pytest.approx((7.5 + math.sqrt(800)) / 5)
    assert m.precision20 == pytest.approx(4 / 5)
    # errors 0, 0, 2.5, 5, 28.3: ≤ 2 px → 2/5, ≤ 3 px → 3/5, ≤ 5 px → 4/5, ≤ 28 px → 4/5, ≤ 29 px → 1.
    np.testing.assert_allclose(m.precision[[2, 3, 5, 28, 29]], [0.4, 0.6, 0.8, 0.8, 1.0])
    assert (m.num_frames, m.num_excluded) == (5, 0)
    assert pred[0, 0] == 50  # the caller's array is not modified


def test_nan_ground_truth_frames_excluded_and_counted():
    pred, gt = five_frames()
    # Insert two unannotated frames (with terrible predictions) at positions 2 and 5.
    gt_nan = np.insert(gt, [2, 4], np.nan, axis=0)
    pred_nan = np.insert(pred, [2, 4], [999, 999, 1, 1], axis=0)
    m = evaluate_sequence(pred_nan, gt_nan)
    ref = evaluate_sequence(pred, gt)
    assert (m.num_frames, m.num_excluded) == (7, 2)
    assert np.isnan(m.ious[[2, 5]]).all() and np.isnan(m.errors[[2, 5]]).all()
    for attr in ("auc", "precision20", "success_rate", "mean_iou", "cle"):
        assert getattr(m, attr) == pytest.approx(getattr(ref, attr)), attr
    np.testing.assert_allclose(m.success, ref.success)


def test_invalid_inputs_rejected():
    pred, gt = five_frames()
    with pytest.raises(ValueError, match="frame 0"):
        evaluate_sequence(pred, np.vstack([[np.nan] * 4, gt[1:]]))
    bad = pred.copy()
    bad[3] = np.nan
    with pytest.raises(ValueError, match=r"frames \[3\]"):
        evaluate_sequence(bad, gt)
    with pytest.raises(ValueError, match=r"\[T, 4\]"):
        evaluate_sequence(pred[:4], gt)
    with pytest.raises(ValueError):
        aggregate([])


def test_aggregate_is_mean_of_per_sequence_curves():
    # A (2 frames): IoUs 1, 0.5; errors 0, 2.5.  B (4 frames): IoUs 1, 0, 0, 0; errors 0, big.
    gt_a, gt_b = np.tile(GT, (2, 1)), np.tile(GT, (4, 1))
    pred_a = np.array([GT, (0, 0, 10, 5)], float)
    pred_b = np.array([GT] + [(100, 100, 10, 10)] * 3, float)
    a, b = evaluate_sequence(pred_a, gt_a, "a"), evaluate_sequence(pred_b, gt_b, "b")
    agg = aggregate([a, b])
    # Success at 0.5: A 1/2, B 1/4 → mean 0.375 (pooled frames would give 2/6).
    assert agg.success[10] == pytest.approx(0.375)
    # AUC: A = (20 + 10) / 2 / 21 = 15/21, B = (20 + 0·3) / 4 / 21 = 5/21 → mean 10/21
    # (pooled frames would give (20 + 10 + 20) / 6 / 21 = 8.33/21).
    assert agg.auc == pytest.approx(10 / 21)
    assert agg.auc == pytest.approx(success_auc(agg.success))
    # Precision@20: A 1, B 1/4 → 0.625 (pooled: 3/6).
    assert agg.precision20 == pytest.approx(0.625)
    assert agg.precision[20] == pytest.approx(0.625)
    np.testing.assert_allclose(agg.success, (a.success + b.success) / 2)
    assert agg.success_rate == pytest.approx((0.5 + 0.25) / 2)
    assert (agg.num_sequences, agg.num_frames, agg.num_excluded) == (2, 6, 0)


def test_to_dict_is_plain():
    d = evaluate_sequence(*five_frames()).to_dict()
    assert isinstance(d["ious"], list) and isinstance(d["auc"], float) and len(d["success"]) == 21


def test_paired_bootstrap_matches_a_slow_resampling_loop():
    a = np.array([0.9, 0.4, 0.7, 0.55, 0.3])
    b = np.array([0.6, 0.5, 0.7, 0.35, 0.1])
    out = paired_bootstrap(a, b, boot=500, seed=3)
    # Hand values: differences 0.3, -0.1, 0, 0.2, 0.2 -> mean 0.12, a higher on 3 clips.
    assert out["mean"] == pytest.approx(0.12)
    assert (out["wins"], out["num_sequences"]) == (3, 5)
    rng = np.random.default_rng(3)
    draws = rng.integers(0, 5, (500, 5))
    means = []
    for row in draws:  # one resample at a time
        means.append(sum(a[i] - b[i] for i in row) / 5)
    assert out["low"] == pytest.approx(np.percentile(means, 2.5))
    assert out["high"] == pytest.approx(np.percentile(means, 97.5))
    assert out["low"] <= out["mean"] <= out["high"]


def test_paired_bootstrap_is_scipys_paired_percentile_bootstrap():
    # Kept hand-written (docs/design.md: scipy is not in the torch-free install); same draws, same interval.
    stats = pytest.importorskip("scipy.stats")
    rng = np.random.default_rng(0)
    a, b = rng.uniform(0.3, 0.9, 12), rng.uniform(0.3, 0.9, 12)
    out = paired_bootstrap(a, b, boot=2000, seed=5)
    ref = stats.bootstrap((a, b), lambda x, y, axis=-1: np.mean(x - y, axis=axis), paired=True, vectorized=True,
                          n_resamples=2000, method="percentile", confidence_level=0.95, rng=np.random.default_rng(5))
    assert (out["low"], out["high"]) == pytest.approx(tuple(ref.confidence_interval), rel=1e-12)


def test_paired_bootstrap_of_a_constant_difference_has_no_width():
    out = paired_bootstrap(np.full(7, 0.5), np.full(7, 0.25))
    assert out["mean"] == out["low"] == out["high"] == pytest.approx(0.25)
    assert out["wins"] == 7


@pytest.mark.parametrize("a, b, match", [
    ([0.1, 0.2], [0.1], "equal-length"),
    ([], [], "equal-length"),
    ([0.1, np.nan], [0.1, 0.2], "NaN"),
])
def test_paired_bootstrap_refuses_unpaired_or_missing_scores(a, b, match):
    with pytest.raises(ValueError, match=match):
        paired_bootstrap(a, b)


# ----------------------------------------------------------------------------- GOT-10k protocol


@pytest.mark.parametrize("box, clipped", [
    ((10, 10, 20, 20), (10, 10, 20, 20)),    # inside: unchanged
    ((90, 10, 20, 20), (90, 10, 10, 20)),    # past the right border: cut at W = 100
    ((10, 70, 20, 20), (10, 70, 20, 10)),    # past the bottom: cut at H = 80
    ((-5, 10, 20, 20), (0, 10, 20, 20)),     # past the left border: moved in, width kept (not 15)
    ((-5, -8, 20, 20), (0, 0, 20, 20)),
    ((95, 10, -3, 20), (95, 10, 0, 20)),     # negative width: 0
    ((120, 90, 10, 10), (100, 80, 0, 0)),    # outside: an empty box on the corner
])
def test_clip_to_image_the_toolkits_way(box, clipped):
    box = np.array(box, float)
    original = box.copy()
    assert clip_to_image(box, (100, 80)).tolist() == list(clipped)
    np.testing.assert_array_equal(box, original)  # a copy: the toolkit clips its arguments in place


def test_got10k_sequence_by_hand():
    # 100 x 80 image. Frame 0 dropped; frame 3 absent (NaN); frame 4 an empty box (absent too).
    gt = np.array([GT, GT, (-5, 0, 20, 10), (np.nan,) * 4, (1, 1, 0, 5), (90, 70, 20, 20)], float)
    pred = np.array([(50, 50, 5, 5),     # frame 0: ignored (not replaced by gt, not counted)
                     (0, 0, 10, 5),      # 50 / 100 = 0.5
                     (0, 0, 20, 10),     # gt moved to (0, 0, 20, 10): IoU 1 (continuous, unclipped: 15/25)
                     (0, 0, 1, 1),       # absent
                     (0, 0, 1, 1),       # absent
                     (95, 75, 10, 10)],  # both cut: gt (90, 70, 10, 10), pred (95, 75, 5, 5) -> 25 / 100
                    float)
    m = evaluate_got10k_sequence(pred, gt, (100, 80), name="s")
    np.testing.assert_allclose(m.ious, [0.5, 1.0, 0.25], atol=1e-12)
    assert m.ao == pytest.approx(1.75 / 3) and m.sr50 == pytest.approx(1 / 3) and m.sr75 == pytest.approx(1 / 3)
    assert (m.num_frames, m.num_excluded, m.num_runs, m.image_size) == (6, 2, 1, (100, 80))
    np.testing.assert_allclose(got10k_ious(pred[5], gt[5], (100, 80)), 0.25)
    # Two runs of the same sequence are pooled, as the toolkit pools repetitions.
    twice = evaluate_got10k_sequence(np.stack([pred, pred]), gt, (100, 80))
    assert twice.num_runs == 2 and twice.ious.size == 6 and twice.ao == pytest.approx(m.ao)
    assert m.to_dict()["image_size"] == [100, 80] and isinstance(m.to_dict()["ious"], list)


def test_got10k_aggregate_pools_frames():
    # A: 1 counted frame, IoU 1; B: 3 counted frames, IoUs 0.5, 0, 0.8 (all in a 100 x 100 image).
    gt_a, gt_b = np.tile(GT, (2, 1)), np.tile(GT, (4, 1))
    pred_b = np.array([GT, (0, 0, 10, 5), (50, 50, 5, 5), (0, 0, 10, 8)], float)
    a = evaluate_got10k_sequence(gt_a, gt_a, (100, 100), "a")
    b = evaluate_got10k_sequence(pred_b, gt_b, (100, 100), "b")
    agg = aggregate_got10k([a, b])
    # Pooled: (1 + 0.5 + 0 + 0.8) / 4 = 0.575 (the mean of per-sequence AOs would be (1 + 0.4333) / 2).
    assert agg.ao == pytest.approx(0.575) and (agg.num_sequences, agg.num_frames) == (2, 4)
    assert agg.sr50 == pytest.approx(2 / 4)   # 0.5 itself is not above 0.5
    assert agg.sr75 == pytest.approx(2 / 4)   # 1 and 0.8
    assert len(agg.success) == len(GOT10K_THRESHOLDS) == 101 and GOT10K_THRESHOLDS[75] == 0.75
    assert agg.success[50] == agg.sr50 and agg.success[75] == agg.sr75 and agg.success[0] == pytest.approx(3 / 4)
    assert np.isnan(agg.speed_fps)
    # The toolkit's speed: mean of 1 / t over positive, non-NaN per-frame times.
    timed = aggregate_got10k([a, b], frame_times=[np.array([0.5, np.nan]), np.array([[0.25, 0.0], [1.0, 0.5]])])
    assert timed.speed_fps == pytest.approx((2 + 4 + 1 + 2) / 4)


def test_got10k_invalid_inputs_rejected():
    pred, gt = five_frames()
    with pytest.raises(ValueError, match="image_size"):
        evaluate_got10k_sequence(pred, gt, (0, 10))
    with pytest.raises(ValueError, match=r"\[T, 4\] or \[R, T, 4\]"):
        evaluate_got10k_sequence(pred[None, None], gt, (100, 100))
    with pytest.raises(ValueError, match="frame 0"):
        evaluate_got10k_sequence(pred, np.vstack([[np.nan] * 4, gt[1:]]), (100, 100))
    with pytest.raises(ValueError):
        aggregate_got10k([])
