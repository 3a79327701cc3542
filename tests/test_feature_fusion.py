"""Colour / shape / motion fusion detector (siamtrack.runtime.classical.feature_fusion) on synthetic clips."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from siamtrack.data.sequence import Sequence
from siamtrack.eval.baselines import BASELINES, make_baseline
from siamtrack.eval.runner import run_sequence
from siamtrack.geometry import iou_xywh
from siamtrack.runtime.classical.feature_fusion import (FeatureFusionDetector, HSVRange, TrackState, hu_signature,
                                                        learn_hsv_range)

H, W = 200, 320
RED = (40, 40, 210)  # BGR: hue 0 (wraps through 179)
BLUE = (210, 70, 40)  # BGR: hue ~110
GREY = (128, 128, 128)
AXES = (18, 12)  # target ellipse half-axes (pixels)


def _background(seed: int = 0) -> np.ndarray:
    """``[H, W, 3]`` uint8 low-saturation grey-green noise, so only the sprites pass the HSV range."""
    rng = np.random.default_rng(seed)
    noise = cv2.GaussianBlur(rng.normal(0, 1, (H, W)).astype(np.float32), (0, 0), 3.0)
    base = 110 + 40 * noise / (np.abs(noise).max() + 1e-9)
    img = np.stack([base - 5, base + 8, base - 5], axis=2)
    return np.clip(img, 0, 255).astype(np.uint8)


def _ellipse(img: np.ndarray, center, colour, axes=AXES) -> None:
    cv2.ellipse(img, (int(round(center[0])), int(round(center[1]))), axes, 0, 0, 360, colour, thickness=-1)


def _truth(center, axes=AXES) -> np.ndarray:
    """Box of the rasterised ellipse around an integer-rounded ``center``."""
    cx, cy = int(round(center[0])), int(round(center[1]))
    return np.array([cx - axes[0], cy - axes[1], 2 * axes[0] + 1, 2 * axes[1] + 1], dtype=np.float64)


def make_clip(length: int, start=(60.0, 100.0), velocity=(3.0, 0.0), distractor: bool = True,
              occluder: tuple[int, int, int, int] | None = None, seed: int = 0):
    """Red ellipse moving at constant velocity, an optional blue twin moving the other way, an optional
    grey occluder rectangle ``(x, y, w, h)`` drawn over the target.

    Returns:
        ``(frames list of [H, W, 3] uint8, boxes [T, 4] truth of the whole ellipse, centres [T, 2])``.
    """
    bg = _background(seed)
    frames, boxes, centres = [], [], []
    for t in range(length):
        c = (start[0] + velocity[0] * t, start[1] + velocity[1] * t)
        img = bg.copy()
        if distractor:
            _ellipse(img, (W - c[0], 50.0 + 0.5 * t), BLUE)
        _ellipse(img, c, RED)
        if occluder is not None:
            x, y, w, h = occluder
            img[y:y + h, x:x + w] = GREY
        frames.append(img)
        boxes.append(_truth(c))
        centres.append(c)
    return frames, np.stack(boxes), np.asarray(centres)


def run(detector: FeatureFusionDetector, frames, box0):
    detector.init(frames[0], box0)
    out, scores, states = [np.asarray(box0, float)], [np.nan], [detector.state]
    for frame in frames[1:]:
        box, score = detector.update(frame)
        out.append(box)
        scores.append(score)
        states.append(detector.state)
    return np.stack(out), np.asarray(scores), states


# ------------------------------------------------------------------------------- features
def test_hu_signature_of_a_disc_and_its_invariance():
    canvas = np.zeros((200, 200), np.uint8)
    cv2.circle(canvas, (100, 100), 60, 255, -1)
    disc = cv2.findContours(canvas, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)[0][0]
    # A disc's first invariant is 1 / (2 pi) and the others vanish: -log10(1 / (2 pi)) = 0.798.
    sig = hu_signature(disc)
    assert sig[0] == pytest.approx(-np.log10(1 / (2 * np.pi)), abs=0.01)
    assert np.all(sig[1:] > 4)  # near-zero invariants: large -log10, at most 12 (the floor)
    assert np.all(sig[1:] <= 12)

    def contour_of(draw):
        img = np.zeros((200, 200), np.uint8)
        draw(img)
        return cv2.findContours(img, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)[0][0]

    ellipse = contour_of(lambda im: cv2.ellipse(im, (100, 100), (60, 30), 0, 0, 360, 255, -1))
    rotated_small = contour_of(lambda im: cv2.ellipse(im, (80, 120), (30, 15), 35, 0, 360, 255, -1))
    triangle = contour_of(lambda im: cv2.fillPoly(im, [np.array([[20, 180], [180, 180], [100, 30]], np.int32)], 255))
    same = np.abs(hu_signature(ellipse)[:2] - hu_signature(rotated_small)[:2]).max()
    other = np.abs(hu_signature(ellipse)[:2] - hu_signature(triangle)[:2]).max()
    assert same < 0.1 < other


def test_learned_hsv_range_wraps_through_red_and_masks_only_the_target():
    frames, boxes, _ = make_clip(1)
    hsv = cv2.cvtColor(frames[0], cv2.COLOR_BGR2HSV)
    rng = learn_hsv_range(hsv, boxes[0], hue_tolerance=10)
    assert rng.lower[0] > rng.upper[0]  # red: the range wraps 179 → 0
    mask = rng.mask(hsv) > 0
    ref = np.zeros((H, W), np.uint8)
    _ellipse(ref, (60, 100), 255)
    assert (mask & (ref > 0)).sum() / (ref > 0).sum() > 0.98
    assert (mask & (ref == 0)).sum() == 0  # neither the blue twin nor the background


def test_hsv_range_validation():
    with pytest.raises(ValueError, match="out of range"):
        HSVRange((200, 0, 0), (10, 255, 255))
    with pytest.raises(ValueError, match="must not exceed"):
        HSVRange((0, 100, 0), (10, 50, 255))


# ------------------------------------------------------------------------------ tracking
def test_stays_on_target_past_a_same_shape_distractor_and_confirms_after_n_frames():
    frames, boxes, _ = make_clip(40)  # the blue twin crosses the red target's path
    det = FeatureFusionDetector(confirm_frames=4)
    out, scores, states = run(det, frames, boxes[0])
    ious = iou_xywh(out, boxes)
    assert ious.min() > 0.8, ious.round(2)
    assert np.all(scores[1:] > 0.7)
    # The init box is detection 1; updates 1 and 2 are detections 2 and 3 (FOUND), update 3 confirms.
    assert states[:4] == [TrackState.FOUND] * 3 + [TrackState.TRACKING]
    assert all(s is TrackState.TRACKING for s in states[3:])


def test_colour_histogram_rejects_a_same_shape_distractor_inside_the_hsv_range():
    # A range accepting every saturated hue segments the blue twin too: only colour tells them apart.
    frames, boxes, _ = make_clip(30, start=(200.0, 120.0), velocity=(-2.0, 0.0))
    det = FeatureFusionDetector(hsv_range=((0, 80, 60), (179, 255, 255)), confirm_frames=2, search_factor=None)
    out, scores, _ = run(det, frames, boxes[0])
    assert len(det.candidates) == 2
    d_colour = sorted(c.distances[1] for c in det.candidates)
    assert d_colour[0] < 0.1 and d_colour[1] > 0.9
    assert iou_xywh(out, boxes).min() > 0.8


def test_rides_through_partial_occlusion():
    # A grey bar hides the top ~40 % of the ellipse while it passes under it.
    occ = (130, 100 - 12, 60, 10)
    frames, boxes, centres = make_clip(50, occluder=occ)
    out, scores, states = run(FeatureFusionDetector(confirm_frames=3), frames, boxes[0])
    assert np.all(scores[1:] > 0)  # never "no target"
    assert TrackState.NO_TARGET not in states
    # Centre within a few pixels (the box shrinks to the visible part, so compare centres loosely).
    err = np.linalg.norm(out[:, :2] + out[:, 2:] / 2 - (boxes[:, :2] + boxes[:, 2:] / 2), axis=1)
    assert err.max() < 3.0, err.round(1)
    assert states[-1] is TrackState.TRACKING


def test_full_occlusion_goes_lost_coasts_on_kalman_and_recovers():
    # A 70-px-wide grey wall hides the 37-px-wide target completely for several frames.
    occ = (150, 60, 70, 80)
    frames, boxes, centres = make_clip(60, occluder=occ, distractor=False)
    out, scores, states = run(FeatureFusionDetector(confirm_frames=3, lost_frames=25), frames, boxes[0])
    hidden = np.flatnonzero((centres[:, 0] - AXES[0] >= occ[0]) & (centres[:, 0] + AXES[0] < occ[0] + occ[2]))
    assert hidden.size >= 8
    assert all(states[i] is TrackState.LOST for i in hidden)
    assert np.all(scores[hidden] == 0.0)
    # Coasting at constant velocity: the predicted box stays close to the hidden truth.
    err = np.linalg.norm(out[hidden, :2] + out[hidden, 2:] / 2 - centres[hidden] - 0.5, axis=1)
    assert err.max() < 10.0, err.round(1)
    assert states[-1] is TrackState.TRACKING
    assert iou_xywh(out[-5:], boxes[-5:]).min() > 0.8


def test_lost_for_m_frames_then_no_target_when_the_target_leaves():
    frames, boxes, centres = make_clip(60, start=(200.0, 100.0), velocity=(4.0, 0.0), distractor=False)
    m = 6
    out, scores, states = run(FeatureFusionDetector(confirm_frames=2, lost_frames=m), frames, boxes[0])
    assert np.all(np.isfinite(out))
    # First frame on which nothing of the target is segmented (a sliver at the edge is dropped by area).
    gone = int(np.flatnonzero(scores == 0.0)[0])
    assert centres[gone, 0] > W - AXES[0]  # it really left (mostly out of the frame)
    assert states[gone:gone + m] == [TrackState.LOST] * m
    assert all(s is TrackState.NO_TARGET for s in states[gone + m:])
    assert np.all(scores[gone:] == 0.0)


def test_reacquires_from_no_target_through_found():
    frames, boxes, _ = make_clip(12, distractor=False)
    empty = _background()
    det = FeatureFusionDetector(confirm_frames=3, lost_frames=2)
    det.init(frames[0], boxes[0])
    states = []
    for _ in range(4):
        det.update(empty)
        states.append(det.state)
    # No detection from FOUND: straight to NO_TARGET (an unconfirmed target has no trajectory to coast on).
    assert states == [TrackState.NO_TARGET] * 4
    seen = []
    for frame in frames[1:5]:
        _, score = det.update(frame)
        seen.append((det.state, score > 0))
    assert seen == [(TrackState.FOUND, True), (TrackState.FOUND, True), (TrackState.TRACKING, True),
                    (TrackState.TRACKING, True)]


def test_runs_in_the_eval_runner_and_is_a_baseline():
    frames, boxes, _ = make_clip(20, start=(250.0, 100.0), velocity=(5.0, 0.0))
    seq = Sequence(name="leaves", frames=frames, boxes=boxes)
    result = run_sequence(make_baseline("feature_fusion"), seq)
    assert np.all(np.isfinite(result.boxes))
    assert np.all((result.scores[1:] >= 0) & (result.scores[1:] <= 1))
    assert "feature_fusion" in BASELINES


def test_input_checks():
    frames, boxes, _ = make_clip(2)
    det = FeatureFusionDetector()
    with pytest.raises(RuntimeError, match="before init"):
        det.update(frames[0])
    with pytest.raises(ValueError, match="positive width"):
        det.init(frames[0], (10, 10, 0, 5))
    with pytest.raises(ValueError, match="4 numbers"):
        det.init(frames[0], (10, 10, 5))
    with pytest.raises(ValueError, match="outside"):
        det.init(frames[0], (-50, 10, 5, 5))
    with pytest.raises(ValueError, match="uint8"):
        det.init(frames[0].astype(np.float64), boxes[0])
    det.init(frames[0], boxes[0])
    with pytest.raises(ValueError, match="shape"):
        det.update(frames[1][None])
    with pytest.raises(ValueError, match="gamma"):
        FeatureFusionDetector(gamma=0.0)
    with pytest.raises(ValueError, match="unknown state"):
        FeatureFusionDetector(weights={"SEARCHING": (1, 1, 1)})
    with pytest.raises(ValueError, match="non-negative"):
        FeatureFusionDetector(weights={"LOST": (1, -1, 1)})
    with pytest.raises(ValueError, match="confirm_frames"):
        FeatureFusionDetector(confirm_frames=0)
