"""VOT supervised protocol against hand-computed values: overlaps, failure + re-init, accuracy, EAO."""

from __future__ import annotations

import numpy as np
import pytest

from siamtrack.data.sequence import Sequence
from siamtrack.eval.vot import (FAILED, INITIALISED, SKIPPED, TRACKED, VotRun, VotSettings, accuracy_mask,
                                aggregate_vot, auto_eao_range, expected_average_overlap, expected_overlap_curve,
                                fragments, overlap_pixel_inclusive, region_overlap, run_vot_sequence, score_vot,
                                vot_sequence_metrics)

G = (4.0, 4.0, 10.0, 10.0)
S, I, F, T = SKIPPED, INITIALISED, FAILED, TRACKED
nan = float("nan")


# ----------------------------------------------------------------------------- overlaps


@pytest.mark.parametrize("a, b, continuous, inclusive, bounds", [
    # Integer boxes inside the frame: both conventions agree (inter 5·5 = 25, union 175).
    ((0, 0, 10, 10), (5, 5, 10, 10), 25 / 175, 25 / 175, None),
    # Touching at x = 10: pixel columns 0…9 and 10…14 share none.
    ((0, 0, 10, 10), (10, 0, 5, 5), 0.0, 0.0, None),
    # Sub-pixel shift 0.4: continuous 96 / 104; VOT rounds columns 0.4…9.4 to 0…9 → identical.
    ((0, 0, 10, 10), (0.4, 0, 10, 10), 96 / 104, 1.0, None),
    # Half-pixel shift: C round(0.5) = 1, round(9.5) = 10 → columns 1…10 vs 0…9: 9·10 / 110.
    # (numpy's round-half-even would give 0…10 and 10/11.)  Continuous: 95 / 105.
    ((0, 0, 10, 10), (0.5, 0, 10, 10), 95 / 105, 9 / 11, None),
    # Frame 12 px wide: columns 8…17 are clipped to 8…11 (4·10 = 40 px); inter columns 8…9 → 20;
    # union 40 + 100 − 20 = 120 → 1/6. Continuous ignores the frame: 20 / 180.
    ((8, 0, 10, 10), (0, 0, 10, 10), 20 / 180, 20 / 120, (12, 40)),
])
def test_overlap_conventions(a, b, continuous, inclusive, bounds):
    a, b = np.array(a, float), np.array(b, float)
    assert region_overlap(a, b, "continuous", bounds) == pytest.approx(continuous, abs=1e-12)
    assert overlap_pixel_inclusive(a, b, bounds) == pytest.approx(inclusive, abs=1e-12)
    assert overlap_pixel_inclusive(b, a, bounds) == pytest.approx(inclusive, abs=1e-12)
    with pytest.raises(ValueError, match="overlap mode"):
        region_overlap(a, b, "bogus")


# ----------------------------------------------------------------------------- the protocol


class ScriptedTracker:
    """Answers ``G`` shifted by ``shifts[t]`` px in x, reading the frame index from pixel (0, 0)."""

    def __init__(self, shifts: dict[int, float]):
        self.shifts = shifts
        self.inits: list[tuple[int, list]] = []
        self.updates: list[int] = []

    def init(self, frame, box):
        self.inits.append((int(frame[0, 0, 0]), np.asarray(box, float).tolist()))

    def update(self, frame):
        t = int(frame[0, 0, 0])
        self.updates.append(t)
        return np.array(G) + [self.shifts.get(t, 0.0), 0, 0, 0], 1.0


def indexed_sequence(length: int, absent: tuple[int, ...] = ()) -> Sequence:
    frames = [np.full((32, 32, 3), t, np.uint8) for t in range(length)]
    boxes = np.tile(G, (length, 1))
    boxes[list(absent)] = np.nan
    return Sequence(name="scripted", boxes=boxes, frames=frames, attributes=("occlusion",))


def test_failure_and_reinit_by_hand():
    # Frame 4: shift 5 → IoU 50 / 150 = 1/3; frame 5: shift 20 → IoU 0 → failure; re-init 5 frames
    # later at 10 (6…9 not tracked). Frame 12: IoU 1/3 again. Frame 15 has no ground truth: a
    # shift-20 box there is neither a failure nor an accuracy frame.
    seq = indexed_sequence(20, absent=(15,))
    tracker = ScriptedTracker({4: 5.0, 5: 20.0, 12: 5.0, 15: 20.0})
    run = run_vot_sequence(tracker, seq, VotSettings(skip=5, burnin=3))
    assert run.states.tolist() == [I, T, T, T, T, F, S, S, S, S, I, T, T, T, T, T, T, T, T, T]
    np.testing.assert_allclose(run.overlaps, [nan, 1, 1, 1, 1 / 3, 0, nan, nan, nan, nan, nan,
                                              1, 1 / 3, 1, 1, nan, 1, 1, 1, 1])
    assert tracker.inits == [(0, list(G)), (10, list(G))]            # re-initialised with the ground truth
    assert tracker.updates == [1, 2, 3, 4, 5, *range(11, 20)]       # skipped frames never reach the tracker
    assert run.failure_frames.tolist() == [5] and run.init_frames.tolist() == [0, 10]
    assert np.isnan(run.boxes[6:10]).all() and run.attributes == ("occlusion",)

    # burnin = 3 leaves out frames 0, 1, 2 and 10, 11, 12; failure frame 5 and absent frame 15 are
    # out too. Left: 3 (1), 4 (1/3), 13, 14, 16, 17, 18, 19 (1 each) → (7 + 1/3) / 8 = 11/12.
    m = vot_sequence_metrics(run, VotSettings(burnin=3))
    assert m.accuracy == pytest.approx(11 / 12)
    assert (m.failures, m.num_frames, m.num_accuracy_frames) == (1, 20, 8)
    assert m.failures_per_100 == pytest.approx(5.0)                  # 100 · 1 / 20


def test_default_burnin_counts_the_init_frame():
    # No failure on 15 frames; burnin 10 = the init frame and the 9 after it → accuracy from frame 10.
    run = run_vot_sequence(ScriptedTracker({11: 5.0}), indexed_sequence(15))
    assert accuracy_mask(run).nonzero()[0].tolist() == [10, 11, 12, 13, 14]
    assert vot_sequence_metrics(run).accuracy == pytest.approx((4 + 1 / 3) / 5)


def test_reinit_frame_without_target_moves_on():
    # Failure at 2 → re-init due at 7, which has no ground truth → re-init at 8.
    run = run_vot_sequence(ScriptedTracker({2: 20.0}), indexed_sequence(12, absent=(7,)))
    assert run.states.tolist() == [I, T, F, S, S, S, S, S, I, T, T, T]


def test_failure_near_the_end_stops():
    run = run_vot_sequence(ScriptedTracker({8: 20.0}), indexed_sequence(10))
    assert run.states.tolist() == [I, T, T, T, T, T, T, T, F, S]


def test_pixel_inclusive_changes_what_fails():
    # Shift 9.6: continuous overlap (0.4 · 10) / (200 − 4) = 4/196 > 0 (no failure); the VOT pixel
    # count rounds the box to columns 14…23 against 4…13 → 0 → failure.
    seq = indexed_sequence(4)
    cont = run_vot_sequence(ScriptedTracker({2: 9.6}), seq, VotSettings(overlap="continuous"))
    incl = run_vot_sequence(ScriptedTracker({2: 9.6}), seq, VotSettings(overlap="pixel_inclusive"))
    assert cont.states.tolist() == [I, T, T, T] and cont.overlaps[2] == pytest.approx(4 / 196)
    assert incl.states.tolist() == [I, T, F, S]


# ----------------------------------------------------------------------------- EAO


def hand_runs() -> list[VotRun]:
    # A: 6 frames, never fails. B: 8 frames, fails at frame 3 (too late to re-initialise).
    a = VotRun("a", [I, T, T, T, T, T], [nan, .8, .6, .4, .8, .6])
    b = VotRun("b", [I, T, T, F, S, S, S, S], [nan, .5, .7, 0, nan, nan, nan, nan])
    return [a, b]


def test_expected_overlap_curve_by_hand():
    # Φ(L) = mean over fragments of mean(o_1 … o_{L−1}); B is zero-padded after its failure,
    # A drops out once L > 6 (its length).
    #   Φ(2) = (.8 + .5) / 2 = .65          Φ(3) = (.7 + .6) / 2 = .65
    #   Φ(4) = (.6 + 1.2/3) / 2 = .5        Φ(5) = (2.6/4 + 1.2/4) / 2 = .475
    #   Φ(6) = (3.2/5 + 1.2/5) / 2 = .44    Φ(7) = 1.2/6 = .2      Φ(8) = 1.2/7
    curve = expected_overlap_curve(hand_runs())
    np.testing.assert_allclose(curve, [1, .65, .65, .5, .475, .44, .2, 1.2 / 7])
    assert expected_average_overlap(curve, (2, 6)) == pytest.approx((.65 + .65 + .5 + .475 + .44) / 5)  # .543
    assert expected_average_overlap(curve, (7, 8)) == pytest.approx((.2 + 1.2 / 7) / 2)
    assert np.isnan(expected_average_overlap(curve, (20, 30)))        # nothing there


def test_fragments_split_at_reinit():
    # Fails at 2, re-initialised at 7 (skip 5), then tracks to the end.
    c = VotRun("c", [I, T, F, S, S, S, S, I, T, T, T, T], [nan, .9, 0, nan, nan, nan, nan, nan, .5, .5, .5, .5])
    (f1, failed1), (f2, failed2) = fragments(c)
    np.testing.assert_allclose(f1, [nan, .9, 0])
    np.testing.assert_allclose(f2, [nan, .5, .5, .5, .5])
    assert failed1 and not failed2
    curve = expected_overlap_curve([c], max_length=6)
    # Φ(2) = (.9 + .5)/2; Φ(3) = ((.9 + 0)/2 + .5)/2; Φ(5) = (.9/4 + .5)/2; Φ(6) = .9/5 (f2 has 5 frames)
    np.testing.assert_allclose(curve, [1, .7, .475, (.3 + .5) / 2, (.225 + .5) / 2, .18])


def test_eao_skips_absent_frames_in_running_mean():
    run = VotRun("d", [I, T, T, T], [nan, .6, nan, .2])  # frame 2 has no target
    np.testing.assert_allclose(expected_overlap_curve([run]), [1, .6, .6, .4])


def test_aggregate_vot_by_hand():
    runs = hand_runs()
    agg = aggregate_vot(runs, VotSettings(burnin=1), eao_range=(2, 6))
    # burnin 1 drops only the init frames: A's accuracy = 3.2 / 5 = .64, B's = 1.2 / 2 = .6 (failure
    # frame excluded) → mean of sequences .62.
    assert agg.accuracy == pytest.approx(.62)
    assert (agg.failures, agg.num_frames, agg.num_sequences) == (1, 14, 2)
    assert agg.failures_per_100 == pytest.approx(100 / 14)
    assert agg.eao == pytest.approx(.543) and agg.eao_range == (2, 6)


def test_score_vot_per_attribute_uses_one_range():
    a, b = hand_runs()
    a.attributes, b.attributes = ("x",), ("x", "y")
    scored = score_vot([a, b], VotSettings(eao_range=(2, 6)))
    assert set(scored.attributes) == {"all", "x", "y"}
    assert scored.attributes["y"].eao_range == (2, 6)
    assert scored.attributes["y"].eao == pytest.approx((.5 + .6 + .4 + .3 + .24) / 5)  # B alone
    assert scored.attributes["x"].eao == pytest.approx(scored.aggregate.eao)


def test_auto_eao_range():
    low, high = auto_eao_range([80] * 12)
    assert 2 <= low < high == 80                                   # clipped to the longest sequence
    rng = np.random.default_rng(0)
    lengths = rng.integers(150, 600, 60)
    low, high = auto_eao_range(lengths)
    assert lengths.min() <= low < high <= lengths.max()
    # about half of the sequences' lengths fall in the range (the KDE holds 0.5 of the mass)
    assert 0.3 <= np.mean((lengths >= low) & (lengths <= high)) <= 0.7


def test_settings_and_run_validation():
    with pytest.raises(ValueError, match="skip"):
        VotSettings(skip=0)
    with pytest.raises(ValueError, match="overlap"):
        VotSettings(overlap="inclusive")
    with pytest.raises(ValueError, match="eao_range"):
        VotSettings(eao_range=(10, 5))
    with pytest.raises(ValueError, match="frame 0"):
        VotRun("x", [T, T], [1, 1])
