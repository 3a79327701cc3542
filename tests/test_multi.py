"""Multi-target controller, median flow and tracker steering (siamtrack.runtime.multi / median_flow / steering)."""

from __future__ import annotations

import copy
from pathlib import Path

import cv2
import numpy as np
import pytest

from siamtrack.eval.baselines import TemplateMatchingTracker
from siamtrack.geometry import box_center, iou_xywh
from siamtrack.runtime import load_bundle_meta, tracker_from_backend
from siamtrack.runtime.backends.onnxruntime import OrtBackend
from siamtrack.runtime.bundle import BundleError
from siamtrack.runtime.kalman import ConstantVelocityKalman
from siamtrack.runtime.median_flow import MedianFlow, grid_points
from siamtrack.runtime.multi import (Hysteresis, MultiTargetConfig, MultiTargetController, ScoreConfidence,
                                     fuse_candidates, probe_centers, resolve_duplicates, validate_boxes)
from siamtrack.runtime.siamfc import ScoreMapTracker
from siamtrack.runtime.siamrpn import SiamRPNTracker
from siamtrack.runtime.steering import Steerable, TemplateUpdatable
from test_runtime import TOY_META, FakeBackend, delta_response
from test_runtime_bundle import make_toy_bundle, make_two_square_clip

SIDE = 32


# ----------------------------------------------------------- synthetic clips
def _texture(rng: np.random.Generator, shape: tuple[int, int], sigma: float) -> np.ndarray:
    """Smooth random texture in [0, 1], ``[H, W]`` float32."""
    t = cv2.GaussianBlur(rng.standard_normal(shape).astype(np.float32), (0, 0), sigma)
    return (t - t.min()) / (t.max() - t.min())


def crossing_clip(n: int = 40, size: tuple[int, int] = (240, 320), seed: int = 0):
    """Two textured squares on a textured background whose paths cross mid-clip.

    Target 0 (red checkerboard) goes left → right and down, target 1 (green/blue
    blobs) right → left and down; they overlap completely around frame 20, with
    0 drawn in front, so 1 is hidden for a few frames.

    Returns:
        ``(frames, gt)``: ``n`` ``[H, W, 3]`` uint8 BGR frames, ``[n, 2, 4]`` ground-truth boxes.
    """
    rng = np.random.default_rng(seed)
    h, w = size
    background = np.repeat((60 + 80 * _texture(rng, (h, w), 3.0))[:, :, None], 3, axis=2).astype(np.uint8)
    yy, xx = np.mgrid[:SIDE, :SIDE]
    checker = ((yy // 8 + xx // 8) % 2).astype(np.float32)
    patch0 = np.stack([40 + 60 * checker, 40 + 40 * checker, 150 + 100 * checker], axis=2).astype(np.uint8)
    blobs = _texture(rng, (SIDE, SIDE), 2.0)
    patch1 = np.stack([120 + 130 * blobs, 200 - 120 * blobs, 30 + 40 * blobs], axis=2).astype(np.uint8)
    paths = {0: (np.array([20.0, 70.0]), np.array([268.0, 140.0])),
             1: (np.array([268.0, 70.0]), np.array([20.0, 140.0]))}
    frames, gt = [], np.zeros((n, 2, 4))
    for t in range(n):
        frame = background.copy()
        for k, patch in ((1, patch1), (0, patch0)):  # 0 last: it passes in front
            start, end = paths[k]
            x, y = (int(round(v)) for v in start + (end - start) * t / (n - 1))
            frame[y:y + SIDE, x:x + SIDE] = patch
            gt[t, k] = (x, y, SIDE, SIDE)
        frames.append(frame)
    return frames, gt


class SteerableNCC(TemplateMatchingTracker):
    """The NCC baseline plus ``set_search_center`` (it has a fixed size, so ``size`` is ignored)."""

    def set_search_center(self, center, size=None) -> None:
        size = self._box[2:]
        self._box = np.concatenate([np.asarray(center, dtype=np.float64) - size / 2.0, size])


def run_clip(controller: MultiTargetController, frames, gt):
    """``(ious [T, K] vs own truth, ious_other [T, K] vs the other target's truth, tracked [T, K], states)``."""
    log = [controller.init(frames[0], gt[0])]
    log += [controller.update(frame) for frame in frames[1:]]
    boxes = np.array([[s.box for s in states] for states in log])
    tracked = np.array([[s.tracked for s in states] for states in log])
    return iou_xywh(boxes, gt), iou_xywh(boxes, gt[:, ::-1]), tracked, log


@pytest.fixture(scope="module")
def clip():
    return crossing_clip()


# --------------------------------------------------------- crossing targets
def test_identities_survive_the_crossing(clip) -> None:
    frames, gt = clip
    iou, iou_other, tracked, _ = run_clip(MultiTargetController(SteerableNCC), frames, gt)
    # The hidden target must have been declared lost while hidden, and found again.
    assert not tracked[15:25, 1].all() and tracked[-10:].all()
    # While tracked, every box sits on its own object, never on the other one.
    assert np.all(iou[tracked] > 0.8)
    assert np.all(iou[tracked] > iou_other[tracked])
    # After the crossing both identities are where they should be.
    assert iou[-10:].min() > 0.9, iou[-10:]


def test_without_steering_the_hidden_target_is_not_reacquired(clip) -> None:
    # Same clip, plain NCC (no set_search_center): the Kalman filter cannot move its
    # search, so target 1 stays lost once it was hidden. This is what steering buys.
    frames, gt = clip
    _, _, tracked, _ = run_clip(MultiTargetController(TemplateMatchingTracker), frames, gt)
    assert tracked[-10:, 0].all() and not tracked[-10:, 1].any()


def test_crossing_with_median_flow_fusion(clip) -> None:
    frames, gt = clip
    iou, iou_other, tracked, log = run_clip(
        MultiTargetController(SteerableNCC, MultiTargetConfig(median_flow=True)), frames, gt)
    sources = {s.source for states in log for s in states}
    assert "fused" in sources
    assert np.all(iou[tracked] > iou_other[tracked]) and iou[-10:].min() > 0.9


def test_toy_bundle_tracks_two_targets(tmp_path: Path) -> None:
    # A real exported bundle (ONNX on onnxruntime) behind the controller, one shared backend.
    bundle = make_toy_bundle(tmp_path / "toy")
    meta = load_bundle_meta(bundle)
    backend = OrtBackend(bundle, meta, threads=1)
    frames, gt = make_two_square_clip(12)
    controller = MultiTargetController(lambda: tracker_from_backend(backend, meta),
                                       MultiTargetConfig(confidence="relative"))
    iou, _, tracked, _ = run_clip(controller, frames, gt)
    assert all(isinstance(t, ScoreMapTracker) for t in controller.trackers)
    assert tracked.all() and iou[-1].min() > 0.7, iou[-1]


# -------------------------------------------------------------- fake trackers
def _frames(n: int, size=(240, 320)) -> list[np.ndarray]:
    """Frames that carry their own index in pixel (0, 0) (the fakes read it)."""
    out = []
    for t in range(n):
        frame = np.zeros((*size, 3), np.uint8)
        frame[0, 0, 0] = t
        out.append(frame)
    return out


class LocalSearchTracker:
    """Finds the target only within ``radius`` of its search centre; records where it searched.

    Args:
        truth: ``t -> [2] centre`` or ``None`` (target invisible at frame ``t``).
        radius: Search radius in pixels.
        steerable: Expose ``set_search_center``.
    """

    def __init__(self, truth, radius: float = 20.0, hit: float = 0.9, miss: float = 0.1) -> None:
        self.truth, self.radius, self.hit, self.miss = truth, radius, hit, miss
        self.searched: list[tuple[int, np.ndarray]] = []
        self.template_updates: list[tuple[int, float]] = []
        self.inits = 0

    def init(self, frame, box) -> None:
        self.center, self.size = box_center(np.asarray(box, float)), np.asarray(box, float)[2:]
        self.inits += 1

    def set_search_center(self, center, size=None) -> None:
        self.center = np.asarray(center, dtype=np.float64).copy()

    def update(self, frame):
        t = int(frame[0, 0, 0])
        self.searched.append((t, self.center.copy()))
        truth = self.truth(t)
        score = self.miss
        if truth is not None and np.linalg.norm(np.asarray(truth) - self.center) <= self.radius:
            self.center, score = np.asarray(truth, dtype=np.float64), self.hit
        return np.concatenate([self.center - self.size / 2, self.size]), score

    def update_template(self, frame, box, rate=1.0) -> None:
        self.template_updates.append((int(frame[0, 0, 0]), float(rate)))


class ScriptedTracker:
    """Returns scripted boxes and scores, one per update (not steerable)."""

    def __init__(self, boxes, scores) -> None:
        self.boxes, self.scores, self.k = np.asarray(boxes, float), list(scores), 0
        self.inits = 0

    def init(self, frame, box) -> None:
        self.inits += 1

    def update(self, frame):
        box, score = self.boxes[min(self.k, len(self.boxes) - 1)], self.scores[self.k]
        self.k += 1
        return box.copy(), score


def _factory(*trackers):
    it = iter(trackers)
    return lambda: next(it)


# ------------------------------------------------------------------- Kalman
def test_kalman_prediction_is_the_search_centre() -> None:
    velocity = np.array([4.0, -2.0])
    truth = lambda t: np.array([60.0, 150.0]) + velocity * t  # noqa: E731
    tracker = LocalSearchTracker(truth)
    cfg = MultiTargetConfig(process_noise=0.5, measurement_noise=2.0)
    controller = MultiTargetController(_factory(tracker), cfg)
    frames = _frames(25)
    controller.init(frames[0], [np.concatenate([truth(0) - 10, [20, 20]])])
    kalman = ConstantVelocityKalman(0.5, 2.0)  # the same filter, fed by hand
    kalman.init(truth(0))
    for t, frame in enumerate(frames[1:], 1):
        expected = kalman.predict()
        controller.update(frame)
        searched_at = tracker.searched[-1][1]
        np.testing.assert_allclose(searched_at, expected, atol=1e-9)
        kalman.update(truth(t))
    # Once the velocity is learnt the search starts on the target's new position,
    # not on the last one (4.5 px behind): the prediction, not the past, steers it.
    assert np.linalg.norm(tracker.searched[-1][1] - truth(24)) < 0.1
    assert np.linalg.norm(tracker.searched[-1][1] - truth(23)) > 4.0


def test_steering_can_be_switched_off() -> None:
    truth = lambda t: np.array([60.0 + 4 * t, 100.0])  # noqa: E731
    tracker = LocalSearchTracker(truth)
    controller = MultiTargetController(_factory(tracker), MultiTargetConfig(steer=False))
    frames = _frames(6)
    controller.init(frames[0], [[50, 90, 20, 20]])
    for frame in frames[1:]:
        controller.update(frame)
    # Each search starts where the tracker itself ended: at the previous truth.
    for t, centre in tracker.searched[1:]:
        np.testing.assert_allclose(centre, truth(t - 1))


# --------------------------------------------------------------- hysteresis
def test_hysteresis_transitions_by_hand() -> None:
    scores = [0.9, 0.6, 0.56, 0.54, 0.6, 0.64, 0.65, 0.56, 0.55, 0.549, 0.7]
    expected = [True, True, True, False, False, False, True, True, True, False, True]
    gate = Hysteresis(0.65, 0.55)
    assert [gate.step(s) for s in scores] == expected
    gate = Hysteresis(0.65, 0.55)
    assert gate.step(float("nan")) is False  # no score, no confidence


def test_hysteresis_through_the_controller() -> None:
    scores = [0.9, 0.6, 0.54, 0.6, 0.66, 0.56, 0.2]
    expected = [True, True, False, False, True, True, False]
    boxes = [[10.0 + 3 * k, 20.0, 20.0, 20.0] for k in range(1, len(scores) + 1)]
    boxes[2] = [200.0, 20.0, 20.0, 20.0]  # the rejected measurement is far off
    controller = MultiTargetController(_factory(ScriptedTracker(boxes, scores)))
    frames = _frames(len(scores) + 1)
    controller.init(frames[0], [[10, 20, 20, 20]])
    states = [controller.update(f)[0] for f in frames[1:]]
    assert [s.tracked for s in states] == expected
    assert [s.lost_frames for s in states] == [0, 0, 1, 2, 0, 0, 1]
    assert states[4].source == "reacquired"
    # A lost target is reported at its Kalman prediction, not at the rejected measurement.
    assert states[2].source == "predicted" and 16.0 < states[2].box[0] < 25.0


@pytest.mark.parametrize("high, low", [(0.5, 0.6), (float("nan"), 0.5)])
def test_bad_thresholds_are_rejected(high: float, low: float) -> None:
    with pytest.raises(ValueError, match="low|finite"):
        Hysteresis(high, low)
    with pytest.raises(ValueError):
        MultiTargetConfig(high=high, low=low)


def test_config_rejects_bad_values_and_unknown_keys() -> None:
    with pytest.raises(ValueError, match="duplicate_iou"):
        MultiTargetConfig(duplicate_iou=1.5)
    with pytest.raises(ValueError, match="unknown multi-target setting.*hgih"):
        MultiTargetConfig.from_mapping({"hgih": 0.7})
    with pytest.raises(ValueError, match="confidence mode"):
        MultiTargetConfig(confidence="softmax")


def test_score_confidence_modes() -> None:
    assert ScoreConfidence("raw")(1.7) == 1.0 and ScoreConfidence("raw")(-0.3) == 0.0
    relative = ScoreConfidence("relative", reference_rate=0.5)
    assert relative(8.0) == 1.0  # the first score is the reference
    assert relative(6.0) == pytest.approx(0.75)
    relative.commit(4.0)  # reference 8 → 8 + 0.5 · (4 − 8) = 6
    assert relative(3.0) == pytest.approx(0.5)
    assert ScoreConfidence(lambda s: s / 10)(5.0) == pytest.approx(0.5)


# --------------------------------------------------------------- duplicates
def test_resolve_duplicates_by_hand() -> None:
    boxes = np.array([[0, 0, 10, 10], [1, 0, 10, 10], [50, 50, 10, 10], [2, 1, 10, 10]], float)
    conf = np.array([0.7, 0.9, 0.8, 0.95])
    # IoU(box0, box1) = 90 / 110 = 0.82; box3 overlaps both; box2 is alone.
    out = resolve_duplicates(boxes, conf, np.array([True, True, True, True]), 0.5)
    assert out.tolist() == [False, False, True, True]
    # A lost target does not suppress anyone.
    out = resolve_duplicates(boxes, conf, np.array([True, True, True, False]), 0.5)
    assert out.tolist() == [False, True, True, False]
    # Above the threshold only: IoU 0.82 is not > 0.85.
    out = resolve_duplicates(boxes[:2], conf[:2], np.array([True, True]), 0.85)
    assert out.tolist() == [True, True]


def test_two_trackers_on_one_object() -> None:
    # Target 1's tracker jumps onto target 0's object at frame 3.
    n = 6
    box0 = [[100.0 + 2 * k, 50.0, 20.0, 20.0] for k in range(1, n)]
    box1 = [[30.0, 150.0, 20.0, 20.0], [30.0, 150.0, 20.0, 20.0]] + [[101.0 + 2 * k, 50.0, 20.0, 20.0]
                                                                     for k in range(3, n)]
    controller = MultiTargetController(_factory(ScriptedTracker(box0, [0.95] * n),
                                                ScriptedTracker(box1, [0.9] * n)),
                                       MultiTargetConfig(duplicate_iou=0.5))
    frames = _frames(n)
    controller.init(frames[0], [[100, 50, 20, 20], [30, 150, 20, 20]])
    states = [controller.update(f) for f in frames[1:]]
    assert [s[0].tracked for s in states] == [True] * 5
    assert [s[1].tracked for s in states] == [True, True, False, False, False]
    # The loser coasts from its own history (standing still at x = 30), not on the winner's object.
    assert abs(states[-1][1].box[0] - 30.0) < 1.0
    threshold_off = MultiTargetController(_factory(ScriptedTracker(box0, [0.95] * n),
                                                   ScriptedTracker(box1, [0.9] * n)),
                                          MultiTargetConfig(duplicate_iou=1.0))
    threshold_off.init(frames[0], [[100, 50, 20, 20], [30, 150, 20, 20]])
    assert all(s.tracked for f in frames[1:] for s in threshold_off.update(f))


# ---------------------------------------------------------- re-acquisition
def _teleport(t: int):
    """Visible moving right until frame 5, hidden 6–9, back 100 px further on from frame 10."""
    if t <= 5:
        return np.array([60.0 + 4 * t, 120.0])
    if t < 10:
        return None
    return np.array([200.0, 120.0])


def test_detector_candidates_reacquire_a_far_target() -> None:
    frames = _frames(14)
    detections = lambda frame: np.array([[20.0, 20.0, 20.0, 20.0, 0.5], [190.0, 110.0, 20.0, 20.0, 0.9]])  # noqa
    results = {}
    for name, detector in (("none", None), ("detector", detections)):
        tracker = LocalSearchTracker(_teleport)
        controller = MultiTargetController(_factory(tracker), detector=detector)
        controller.init(frames[0], [[50, 110, 20, 20]])
        results[name] = [controller.update(f)[0] for f in frames[1:]]
    assert [s.tracked for s in results["none"]][5:] == [False] * 8  # rings do not reach 100 px
    with_detector = results["detector"]
    assert [s.tracked for s in with_detector] == [True] * 5 + [False] * 4 + [True] * 4
    np.testing.assert_allclose(box_center(with_detector[9].box), [200.0, 120.0])


def test_wide_search_rings_while_lost() -> None:
    # Reappears 30 px off the coasting prediction: beyond the 20 px search radius,
    # within one ring (step 1 · 20 px target size).
    def truth(t):
        return np.array([100.0, 120.0]) if t < 3 else (None if t < 5 else np.array([130.0, 120.0]))
    frames = _frames(8)
    for rings, found in ((0, False), (1, True)):
        tracker = LocalSearchTracker(truth)
        controller = MultiTargetController(_factory(tracker), MultiTargetConfig(wide_search_rings=rings))
        controller.init(frames[0], [[90, 110, 20, 20]])
        states = [controller.update(f)[0] for f in frames[1:]]
        assert states[-1].tracked is found
        if found:  # 9 probes per lost frame, and the tracker left at its best probe
            assert sum(1 for t, _ in tracker.searched if t == 4) == 9
            np.testing.assert_allclose(tracker.center, [130.0, 120.0])


def test_probe_centers_by_hand() -> None:
    pts = probe_centers(np.array([100.0, 50.0]), np.array([20.0, 10.0]), 1, 1.5, (320, 240),
                        extra=np.array([[5.0, 5.0], [100.0, 50.0]]))
    assert pts.shape == (10, 2)  # prediction + 8 ring points + 1 new extra (the other duplicates it)
    np.testing.assert_allclose(pts[0], [100, 50])
    assert {tuple(p) for p in pts[1:9]} == {(100 + dx * 30.0, 50 + dy * 30.0) for dx in (-1, 0, 1)
                                            for dy in (-1, 0, 1) if dx or dy}
    np.testing.assert_allclose(pts[-1], [5, 5])
    # In the corner the clipped ring points coincide and merge, first occurrence kept.
    clipped = probe_centers(np.array([0.0, 0.0]), np.array([20.0, 20.0]), 1, 1.0, (320, 240))
    np.testing.assert_allclose(clipped, [[0, 0], [20, 0], [0, 20], [20, 20]])


# ------------------------------------------------------ appearance updates
class UpdatableScriptedTracker(ScriptedTracker):
    """A scripted tracker with ``update_template``, recording when it was called."""

    def __init__(self, boxes, scores) -> None:
        super().__init__(boxes, scores)
        self.template_updates: list[tuple[int, float]] = []

    def update_template(self, frame, box, rate=1.0) -> None:
        self.template_updates.append((int(frame[0, 0, 0]), float(rate)))


def test_template_updates_only_while_confident() -> None:
    scores = [0.9, 0.6, 0.9, 0.3, 0.6, 0.7, 0.9]
    # tracked:  T    T    T    F    F    T    T   (0.6 keeps it tracked but is below θ+)
    tracker = UpdatableScriptedTracker([[90.0, 90.0, 20.0, 20.0]] * len(scores), scores)
    controller = MultiTargetController(_factory(tracker), MultiTargetConfig(appearance_interval=1,
                                                                            appearance_rate=0.2))
    frames = _frames(len(scores) + 1)
    controller.init(frames[0], [[90, 90, 20, 20]])
    for frame in frames[1:]:
        controller.update(frame)
    assert tracker.template_updates == [(1, 0.2), (3, 0.2), (6, 0.2), (7, 0.2)]
    assert tracker.inits == 1  # update_template is used, not a re-init


def test_template_update_interval_overlap_and_reinit_fallback() -> None:
    n = 9
    box0 = [[100.0, 100.0, 20.0, 20.0]] * n
    near = [[200.0, 100.0, 20.0, 20.0]] * 4 + [[105.0, 100.0, 20.0, 20.0]] * (n - 4)  # overlaps from frame 5
    scripted = ScriptedTracker(box0, [0.9] * n)  # no update_template: re-initialised instead
    other = ScriptedTracker(near, [0.9] * n)
    # IoU 0.6 of the overlapping boxes is no duplicate at 0.9, but any overlap blocks updates.
    controller = MultiTargetController(_factory(scripted, other),
                                       MultiTargetConfig(appearance_interval=2, duplicate_iou=0.9))
    frames = _frames(n + 1)
    controller.init(frames[0], [[100, 100, 20, 20], [200, 100, 20, 20]])
    inits = []
    for frame in frames[1:]:
        controller.update(frame)
        inits.append(scripted.inits)
    # Every 2nd confident frame (2, 4) re-inits; from frame 5 the other target's
    # box overlaps, so no more updates.
    assert inits == [1, 2, 2, 3, 3, 3, 3, 3, 3]


# ------------------------------------------------------------------- fusion
def test_fuse_candidates_by_hand() -> None:
    siam = np.array([10.0, 10.0, 20.0, 20.0])
    flow = np.array([12.0, 10.0, 20.0, 20.0])  # IoU 360 / 440 = 0.82: agree
    box, conf, source = fuse_candidates(siam, 0.6, flow, 0.5, fuse_iou=0.3, flow_weight=0.6)
    # weights 0.6 and 0.3: centre x = (0.6 · 20 + 0.3 · 22) / 0.9 = 20.667
    assert source == "fused" and conf == 0.6
    np.testing.assert_allclose(box, [10.0 + 2 / 3, 10.0, 20.0, 20.0])
    far = np.array([60.0, 10.0, 20.0, 20.0])
    assert fuse_candidates(siam, 0.6, far, 0.9)[2] == "flow"  # disagree, flow heavier
    assert fuse_candidates(siam, 0.6, far, 0.9)[1] == pytest.approx(0.9)
    assert fuse_candidates(siam, 0.6, far, 0.5)[2] == "siamese"
    assert fuse_candidates(siam, 0.6, None, 0.0)[2] == "siamese"


# -------------------------------------------------------------- median flow
def _smooth_texture(seed: int, shape=(240, 320)) -> np.ndarray:
    return (255 * _texture(np.random.default_rng(seed), shape, 2.0)).astype(np.uint8)


def test_median_flow_recovers_an_exact_shift() -> None:
    prev = _smooth_texture(0)
    curr = np.roll(prev, (-2, 3), axis=(0, 1))  # content moves dx = +3, dy = −2
    result = MedianFlow().track(prev, curr, (100, 80, 60, 50))
    assert result.ok and result.confidence == 1.0
    np.testing.assert_allclose(result.displacement, [3.0, -2.0], atol=0.01)
    np.testing.assert_allclose(result.box, [103.0, 78.0, 60.0, 50.0], atol=0.01)
    assert result.scale == pytest.approx(1.0, abs=1e-3)


def test_median_flow_scale_change() -> None:
    prev = _smooth_texture(1)
    centre = (160.0, 120.0)  # continuous coords; cv2's rotation centre is in pixel indices
    zoom = cv2.getRotationMatrix2D((centre[0] - 0.5, centre[1] - 0.5), 0.0, 1.1)
    curr = cv2.warpAffine(prev, zoom, (320, 240), flags=cv2.INTER_LINEAR)
    result = MedianFlow().track(prev, curr, (130, 90, 60, 60))
    assert result.ok
    assert result.scale == pytest.approx(1.1, abs=0.01)
    np.testing.assert_allclose(box_center(result.box), centre, atol=0.1)
    np.testing.assert_allclose(result.box[2:], [66.0, 66.0], atol=0.7)


def test_median_flow_rejects_points_by_forward_backward_error() -> None:
    prev = _smooth_texture(0)
    curr = np.roll(prev, (-2, 3), axis=(0, 1))
    box = (100, 80, 60, 50)  # grid columns at x = 103, 109, ..., 157
    noisy = curr.copy()
    noisy[:, 139:] = _smooth_texture(100)[:, 139:]  # the right 40 % of the box is new content
    result = MedianFlow().track(prev, noisy, box)
    col = np.tile(np.arange(10), 10)
    # Points whose whole LK window stays on the shifted texture all come back...
    assert result.inliers[col <= 4].all()
    # ...points on the new content mostly do not (their FB error is large), and are left out.
    assert result.inliers[col >= 8].mean() <= 0.3
    assert np.median(result.fb_error[col >= 8]) > 5.0
    assert result.ok and 0.5 < result.confidence < 0.8
    np.testing.assert_allclose(result.displacement, [3.0, -2.0], atol=0.02)
    # Most of the box on new content: the median FB error says the track failed.
    mostly_noise = curr.copy()
    mostly_noise[:, 115:] = _smooth_texture(100)[:, 115:]
    failed = MedianFlow().track(prev, mostly_noise, box)
    assert not failed.ok and failed.box is None and failed.confidence == 0.0


def test_median_flow_tracker_protocol_and_errors() -> None:
    frames = [np.repeat(np.roll(_smooth_texture(2), (0, 2 * t), axis=(0, 1))[:, :, None], 3, axis=2)
              for t in range(4)]
    flow = MedianFlow()
    with pytest.raises(RuntimeError, match="init"):
        flow.update(frames[0])
    flow.init(frames[0], (100, 100, 40, 40))
    for frame in frames[1:]:
        box, score = flow.update(frame)
    np.testing.assert_allclose(box, [106, 100, 40, 40], atol=0.05)
    assert score == 1.0
    with pytest.raises(ValueError, match="grid"):
        MedianFlow(grid=1)
    with pytest.raises(ValueError, match="fb_threshold"):
        MedianFlow(fb_threshold=0)
    with pytest.raises(ValueError, match="differ in size"):
        flow.track(np.zeros((10, 10), np.uint8), np.zeros((10, 12), np.uint8), (1, 1, 5, 5))
    assert grid_points((0, 0, 10, 20), 2).tolist() == [[2.5, 5.0], [7.5, 5.0], [2.5, 15.0], [7.5, 15.0]]


# ----------------------------------------------------- steering the runtime
FRAME = np.full((240, 320, 3), 50, np.uint8)
BOX = (100.0, 80.0, 40.0, 30.0)


def _meta(**tracker) -> dict:
    meta = copy.deepcopy(TOY_META)
    meta["tracker"].update(tracker)
    return meta


def test_score_map_tracker_set_search_center() -> None:
    backend = FakeBackend(delta_response({1: (8, 8, 1.0)}, 3))  # peak at the crop centre, central scale
    tracker = ScoreMapTracker(backend, _meta(window_influence=0.0, subpixel=True))
    assert isinstance(tracker, Steerable) and isinstance(tracker, TemplateUpdatable)
    with pytest.raises(RuntimeError, match="init"):
        tracker.set_search_center((1, 2))
    tracker.init(FRAME, BOX)
    tracker.set_search_center((200.0, 150.0), size=(80.0, 60.0))
    box, _ = tracker.update(FRAME)
    np.testing.assert_allclose(box_center(box), [200.0, 150.0], atol=1e-3)
    np.testing.assert_allclose(box[2:], [80.0, 60.0])  # scale 2, aspect kept
    with pytest.raises(ValueError, match="search centre"):
        tracker.set_search_center((np.nan, 1.0))
    with pytest.raises(ValueError, match="search size"):
        tracker.set_search_center((1.0, 1.0), size=(0.0, 5.0))


class MeanKernelBackend(FakeBackend):
    """Template output = the exemplar's mean value everywhere (so blends are hand-checkable)."""

    def template(self, exemplar):
        return {"kernel": np.full((1, 1, 15, 15), float(exemplar.mean()), np.float32)}


def test_score_map_tracker_update_template_blends() -> None:
    tracker = ScoreMapTracker(MeanKernelBackend(delta_response({1: (8, 8, 1.0)}, 3)), _meta())
    tracker.init(FRAME, BOX)  # kernel 50 (identity input transform)
    box_before = tracker.box
    tracker.update_template(np.full((240, 320, 3), 150, np.uint8), BOX, rate=0.25)
    np.testing.assert_allclose(tracker._template_outputs["kernel"], 50 * 0.75 + 150 * 0.25)
    np.testing.assert_allclose(tracker.box, box_before)  # search state untouched
    with pytest.raises(ValueError, match="rate"):
        tracker.update_template(FRAME, BOX, rate=1.5)



def test_score_map_tracker_template_rate_blends_every_located_frame() -> None:
    bright = np.full((240, 320, 3), 150, np.uint8)
    tracker = ScoreMapTracker(MeanKernelBackend(delta_response({1: (8, 8, 1.0)}, 3)), _meta(template_rate=0.25))
    tracker.init(FRAME, BOX)  # kernel 50 (identity input transform)
    tracker.update(bright)
    np.testing.assert_allclose(tracker._template_outputs["kernel"], 50 * 0.75 + 150 * 0.25)
    tracker.update(bright)
    np.testing.assert_allclose(tracker._template_outputs["kernel"], (50 * 0.75 + 150 * 0.25) * 0.75 + 150 * 0.25)
    # A flat map locates nothing: centre, size and template all stay.
    flat = ScoreMapTracker(MeanKernelBackend(lambda n: np.zeros((n, 1, 17, 17), np.float32)),
                           _meta(template_rate=0.25))
    flat.init(FRAME, BOX)
    flat.update(bright)
    np.testing.assert_allclose(flat._template_outputs["kernel"], 50.0)
    # The default (key absent, as published) never touches the template.
    still = ScoreMapTracker(MeanKernelBackend(delta_response({1: (8, 8, 1.0)}, 3)), _meta())
    assert still.params.template_rate == 0.0
    still.init(FRAME, BOX)
    still.update(bright)
    np.testing.assert_allclose(still._template_outputs["kernel"], 50.0)


def test_template_update_follows_the_new_box_not_the_old_one() -> None:
    # The peak is 2 cells right of the crop centre, and the frame brightens to the right, so the kernel
    # (the crop's mean) tells which crop was blended in: the one at the moved box.
    ramp = np.repeat(np.tile((np.arange(320) * 0.75).astype(np.uint8), (240, 1))[:, :, None], 3, axis=2)
    tracker = ScoreMapTracker(MeanKernelBackend(delta_response({1: (8, 10, 1.0)}, 3)),
                              _meta(template_rate=1.0, window_influence=0.0, subpixel=True))
    tracker.init(ramp, BOX)
    at_init = tracker._template_outputs["kernel"].copy()
    tracker.update(ramp)
    new_box = tracker.box
    assert new_box[0] > BOX[0] + 5  # moved right
    reference = ScoreMapTracker(MeanKernelBackend(delta_response({1: (8, 8, 1.0)}, 3)), _meta())
    reference.init(ramp, new_box)
    np.testing.assert_allclose(tracker._template_outputs["kernel"], reference._template_outputs["kernel"])
    assert float(tracker._template_outputs["kernel"].mean()) > float(at_init.mean()) + 3


def test_controller_switches_off_the_trackers_own_template_update() -> None:
    # Probing a lost target must not blend the probed crops into its template: the controller's guarded
    # refresh replaces the tracker's per-frame one.
    made = []

    def factory():  # a weak peak: the target is located (the map is not flat) but not confidently
        made.append(ScoreMapTracker(MeanKernelBackend(delta_response({1: (8, 8, 0.1)}, 3)),
                                    _meta(template_rate=0.5)))
        return made[-1]

    controller = MultiTargetController(factory, MultiTargetConfig())
    controller.init(FRAME, [BOX])
    assert made[0].template_rate == 0.0 and made[0].params.template_rate == 0.5
    for _ in range(3):
        controller.update(np.full((240, 320, 3), 150, np.uint8))
    np.testing.assert_allclose(made[0]._template_outputs["kernel"], 50.0)


@pytest.mark.parametrize("value, message", [(1.5, r"tracker\.template_rate=1\.5 must be a number in \[0, 1\]"),
                                            ("fast", r"tracker\.template_rate"), (-0.1, r"tracker\.template_rate")])
def test_template_rate_is_checked_when_the_bundle_is_read(value, message: str) -> None:
    with pytest.raises(BundleError, match=message):
        ScoreMapTracker(MeanKernelBackend(delta_response({}, 3)), _meta(template_rate=value))


def test_siamrpn_tracker_set_search_center_and_update_template() -> None:
    r, k = 17, 1
    offsets = (np.arange(r) - r // 2) * 8.0
    cx, cy = np.meshgrid(offsets, offsets)
    anchors = np.stack([cx.ravel(), cy.ravel(), np.full(r * r, 64.0), np.full(r * r, 64.0)], axis=1)
    meta = {"input": TOY_META["input"], "geometry": TOY_META["geometry"],
            "head": {"type": "rpn", "cls_output": "cls", "loc_output": "loc"},
            "anchors": {"num_anchors": k, "boxes": anchors.tolist()},
            "tracker": {"penalty_k": 0.0, "window_influence": 0.0, "lr": 0.0}}

    class Backend:
        def template(self, exemplar):
            return {"kernel": np.full((1, 2), float(exemplar.mean()), np.float32)}

        def search(self, crops, template_outputs):
            cls = np.zeros((1, 2, r, r), np.float32)
            cls[0, 1, 8, 8] = 10.0  # the centre anchor wins: no motion relative to the search centre
            return {"cls": cls, "loc": np.zeros((1, 4, r, r), np.float32)}

    tracker = SiamRPNTracker(Backend(), meta)
    tracker.init(FRAME, (100.0, 80.0, 40.0, 40.0))
    tracker.set_search_center((210.0, 60.0), size=(30.0, 50.0))
    box, _ = tracker.update(FRAME)
    np.testing.assert_allclose(box, [195.0, 35.0, 30.0, 50.0])  # lr 0: size as set
    tracker.update_template(np.full((240, 320, 3), 90, np.uint8), box, rate=0.5)
    np.testing.assert_allclose(tracker._template_outputs["kernel"], 70.0)
    # tracker.template_rate: the same blend at every update, at the box the update returns.
    meta["tracker"]["template_rate"] = 0.5
    updating = SiamRPNTracker(Backend(), meta)
    updating.init(FRAME, (100.0, 80.0, 40.0, 40.0))
    updating.update(np.full((240, 320, 3), 90, np.uint8))
    np.testing.assert_allclose(updating._template_outputs["kernel"], 70.0)


# -------------------------------------------------------------- validation
@pytest.mark.parametrize("boxes, message", [
    ([], "empty"),
    ([1, 2, 3, 4], r"boxes\[0\] must be a list of 4 numbers"),
    ([[1, 2, 3, 4], [1, 2, 3]], r"boxes\[1\] must be 4 numbers"),
    ([[1, 2, 3, 4], [1, 2, 0, 4]], r"boxes\[1\] must have positive width"),
    ([[1, 2, 3, 4], [[1, 2], [3, 4]]], r"boxes\[1\] must be a list of 4 numbers"),
    (5, "list of"),
])
def test_validate_boxes_errors(boxes, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        validate_boxes(boxes)


def test_controller_usage_errors() -> None:
    controller = MultiTargetController(SteerableNCC)
    with pytest.raises(RuntimeError, match="init"):
        controller.update(FRAME)
    with pytest.raises(TypeError, match="factory"):
        MultiTargetController(None)
    bad = MultiTargetController(_factory(LocalSearchTracker(lambda t: None)), detector=lambda f: np.zeros((2, 3)))
    frames = _frames(3)
    bad.init(frames[0], [[10, 10, 20, 20]])
    bad.update(frames[1])  # lost here; the detector is only asked while a target is lost
    with pytest.raises(ValueError, match=r"detector must return \[M, 4\+\]"):
        bad.update(frames[2])
