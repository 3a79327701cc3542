"""Several targets at once: one single-object tracker and one Kalman filter per target.

:class:`MultiTargetController` drives any trackers with the runtime's
``init(frame, box)`` / ``update(frame) -> (box, score)`` protocol (one
instance per target, from a factory) and adds, per target:

* a constant-velocity Kalman filter (:class:`~siamtrack.runtime.kalman.ConstantVelocityKalman`,
  state ``[x, ẋ, y, ẏ]`` of the box centre) whose one-step prediction is where
  the next search region is centred, for trackers with the optional
  ``set_search_center`` method (:mod:`siamtrack.runtime.steering`); other
  trackers just follow their own estimate;
* a confidence in ``[0, 1]`` from the tracker's score (:class:`ScoreConfidence`)
  and a tracked/lost state with hysteresis (:class:`Hysteresis`: become
  tracked at ``confidence ≥ high``, stay tracked while ``≥ low``), so a score
  hovering at one threshold does not flip the state every frame;
* while lost: the Kalman filter coasts (predicts without measurements), and a
  steerable tracker is run at several probe centres, the prediction, rings
  around it and the centres of an optional detector's candidate boxes
  (``detector(frame) -> [M, 4+]``), keeping the most confident probe. A
  target found again more than one target size away from the prediction
  restarts its Kalman filter there (zero velocity) instead of updating it;
* online appearance updates only while confidently tracked and clear of the
  other targets: ``update_template(frame, box, rate)`` where the tracker has
  it, else a re-``init`` on the box (off by default);
* optionally a median-flow candidate (:class:`~siamtrack.runtime.median_flow.MedianFlow`)
  fused with the tracker's by confidence (:func:`fuse_candidates`).

After all targets have moved, :func:`resolve_duplicates` handles two trackers
locked on the same object (IoU above ``duplicate_iou``): the more confident
keeps it, the other is marked lost and coasts on its own Kalman prediction,
which is also what happens to a target hidden behind another while they cross.

A lost target is reported at its Kalman prediction with its last size.
Boxes are ``(x, y, w, h)`` in the continuous coordinates of
:mod:`siamtrack.geometry`. numpy + cv2 only: no torch.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Any, Callable, Mapping

import numpy as np

from siamtrack.geometry import box_center, iou_xywh, validate_box
from siamtrack.runtime.frames import validate_frame
from siamtrack.runtime.kalman import ConstantVelocityKalman
from siamtrack.runtime.median_flow import MedianFlow, to_gray
from siamtrack.runtime.registry import Tracker

__all__ = ["Hysteresis", "MultiTargetConfig", "MultiTargetController", "ScoreConfidence", "TargetState",
           "fuse_candidates", "probe_centers", "resolve_duplicates", "validate_boxes"]

#: ``detector(frame [H, W, 3] uint8) -> [M, 4+]`` candidate boxes ``(x, y, w, h, ...)``.
Detector = Callable[[np.ndarray], Any]


# ------------------------------------------------------------------ pieces
def validate_boxes(boxes, what: str = "boxes") -> np.ndarray:
    """Check a list of ``(x, y, w, h)`` boxes.

    Args:
        boxes: ``K >= 1`` boxes, e.g. ``[[x, y, w, h], [x, y, w, h]]``.
        what: Name used in error messages.

    Returns:
        ``[K, 4]`` float64.

    Raises:
        ValueError: for an empty or ragged list, or any box that is not four
            finite numbers with positive size (the bad entry is named).
    """
    if isinstance(boxes, np.ndarray):
        rows = list(boxes) if boxes.ndim == 2 else [boxes]
    else:
        try:
            rows = list(boxes)
        except TypeError:
            raise ValueError(f"{what} must be a list of [x, y, w, h] boxes, got {boxes!r}") from None
    if not rows:
        raise ValueError(f"{what} is empty; give at least one [x, y, w, h] box")
    out = []
    for i, row in enumerate(rows):
        try:
            if isinstance(row, (str, bytes)):
                raise TypeError
            values = [float(v) for v in row]  # a nested list or a bare number fails here
        except (TypeError, ValueError):
            raise ValueError(f"{what}[{i}] must be a list of 4 numbers [x, y, w, h], got {row!r} "
                             "(write boxes=[[x,y,w,h],[x,y,w,h]])") from None
        out.append(validate_box(values, f"{what}[{i}]"))
    return np.stack(out)


class Hysteresis:
    """Tracked/lost state with two thresholds.

    Lost → tracked when ``confidence ≥ high``; tracked → lost when
    ``confidence < low``. Between the two the state is kept, so a confidence
    hovering around one threshold does not toggle it.

    Args:
        high: θ+, the confidence needed to (re)become tracked.
        low: θ−, the confidence needed to stay tracked (``low ≤ high``).
        tracked: Initial state.

    Raises:
        ValueError: for non-finite thresholds or ``low > high``.
    """

    def __init__(self, high: float = 0.65, low: float = 0.55, tracked: bool = True) -> None:
        if not (np.isfinite(high) and np.isfinite(low)):
            raise ValueError(f"hysteresis thresholds must be finite, got high={high}, low={low}")
        if low > high:
            raise ValueError(f"hysteresis needs low (θ−) <= high (θ+), got low={low} > high={high}")
        self.high = float(high)
        self.low = float(low)
        self.tracked = bool(tracked)

    def step(self, confidence: float) -> bool:
        """Feed one confidence (non-finite counts as 0) and return the new state."""
        c = float(confidence) if np.isfinite(confidence) else 0.0
        self.tracked = c >= self.low if self.tracked else c >= self.high
        return self.tracked

    def force_lost(self) -> None:
        """Mark lost regardless of confidence (e.g. the duplicate of a more confident target)."""
        self.tracked = False


class ScoreConfidence:
    """Map a tracker's raw score to a confidence in ``[0, 1]``.

    Score ranges are model-specific (SiamRPN: a probability; NCC: a correlation
    in ``[-1, 1]``; SiamFC: an unbounded response), hence the modes:

    * ``"raw"``: ``clip(score, 0, 1)``, for scores that already are probabilities
      or correlations;
    * ``"relative"``: ``clip(score / ref, 0, 1)`` with ``ref`` the first positive
      score after init, then an exponential average (rate ``reference_rate``)
      of the scores at which the target was confidently tracked, for unbounded
      score maps;
    * a callable ``score -> confidence`` (clipped to ``[0, 1]``).

    Args:
        mode: ``"raw"``, ``"relative"`` or a callable.
        reference_rate: Averaging rate of the reference in ``"relative"`` mode, in ``[0, 1]``.

    Raises:
        ValueError: for an unknown mode or a rate outside ``[0, 1]``.
    """

    MODES = ("raw", "relative")

    def __init__(self, mode: str | Callable[[float], float] = "raw", reference_rate: float = 0.05) -> None:
        if not callable(mode) and mode not in self.MODES:
            raise ValueError(f"confidence mode must be one of {self.MODES} or a callable, got {mode!r}")
        if not 0.0 <= reference_rate <= 1.0:
            raise ValueError(f"reference_rate must lie in [0, 1], got {reference_rate}")
        self.mode = mode
        self.reference_rate = float(reference_rate)
        self.reference: float | None = None

    def __call__(self, score: float) -> float:
        """Confidence of ``score`` in ``[0, 1]`` (0 for a non-finite score)."""
        if not np.isfinite(score):
            return 0.0
        if callable(self.mode):
            value = float(self.mode(float(score)))
        elif self.mode == "raw":
            value = float(score)
        else:
            if self.reference is None:
                if score <= 0:
                    return 0.0
                self.reference = float(score)  # the first real response defines "as good as at init"
            value = float(score) / self.reference
        return float(np.clip(value, 0.0, 1.0)) if np.isfinite(value) else 0.0

    def commit(self, score: float) -> None:
        """Fold a score seen while confidently tracked into the ``"relative"`` reference."""
        if self.mode == "relative" and self.reference is not None and np.isfinite(score) and score > 0:
            self.reference += self.reference_rate * (float(score) - self.reference)


def resolve_duplicates(boxes: np.ndarray, confidences: np.ndarray, tracked: np.ndarray,
                       iou_threshold: float) -> np.ndarray:
    """Let only the most confident of overlapping tracked targets stay tracked.

    Greedy over the tracked targets by descending confidence (ties: lower
    index first): a target stays tracked unless its box overlaps an already
    kept one with IoU ``> iou_threshold``.

    Args:
        boxes: ``[K, 4]`` ``(x, y, w, h)``.
        confidences: ``[K]``.
        tracked: ``[K]`` bool, the states before resolution.
        iou_threshold: Mutual IoU above which two targets count as one object.

    Returns:
        ``[K]`` bool, the states after resolution (a subset of ``tracked``).
    """
    boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
    confidences = np.asarray(confidences, dtype=np.float64).reshape(-1)
    out = np.asarray(tracked, dtype=bool).reshape(-1).copy()
    order = [i for i in np.argsort(-confidences, kind="stable") if out[i]]
    kept: list[int] = []
    for i in order:
        if kept and np.max(iou_xywh(boxes[i], boxes[kept])) > iou_threshold:
            out[i] = False
        else:
            kept.append(int(i))
    return out


def fuse_candidates(siam_box: np.ndarray, siam_conf: float, flow_box: np.ndarray | None, flow_conf: float,
                    fuse_iou: float = 0.3, flow_weight: float = 1.0) -> tuple[np.ndarray, float, str]:
    """Combine the tracker's box with a median-flow box by confidence.

    With weights ``w_s = siam_conf`` and ``w_f = flow_weight · flow_conf``:
    boxes that agree (IoU ``≥ fuse_iou``) are averaged (centre and size) with
    those weights and keep the tracker's confidence, since only the tracker
    checks appearance; boxes that disagree are not averaged (the mean of two
    hypotheses is neither): the heavier one wins with its own weight as
    confidence.

    Args:
        siam_box: ``[4]`` tracker box.
        siam_conf: Its confidence in ``[0, 1]``.
        flow_box: ``[4]`` median-flow box, or ``None`` when the flow failed.
        flow_conf: Its confidence (fraction of surviving points).
        fuse_iou: Agreement threshold.
        flow_weight: Trust in the flow relative to the tracker (``≥ 0``).

    Returns:
        ``(box [4], confidence, source)`` with source ``"siamese"``, ``"fused"`` or ``"flow"``.
    """
    siam_box = np.asarray(siam_box, dtype=np.float64)
    w_s, w_f = float(siam_conf), float(flow_weight) * float(flow_conf)
    if flow_box is None or w_f <= 0:
        return siam_box, w_s, "siamese"
    flow_box = np.asarray(flow_box, dtype=np.float64)
    if float(iou_xywh(siam_box, flow_box)) >= fuse_iou:
        if w_s + w_f <= 0:
            return siam_box, w_s, "siamese"
        centre = (w_s * box_center(siam_box) + w_f * box_center(flow_box)) / (w_s + w_f)
        size = (w_s * siam_box[2:] + w_f * flow_box[2:]) / (w_s + w_f)
        return np.concatenate([centre - size / 2.0, size]), w_s, "fused"
    if w_f > w_s:
        return flow_box, float(min(w_f, 1.0)), "flow"
    return siam_box, w_s, "siamese"


def probe_centers(prediction: np.ndarray, size: np.ndarray, rings: int, step: float,
                  frame_size: tuple[int, int], extra: np.ndarray | None = None) -> np.ndarray:
    """Where a lost target is searched for: the prediction, rings around it, extra points.

    Ring ``k`` holds the 8 points ``prediction + k · step · max(w, h) · (dx, dy)``,
    ``dx, dy ∈ {−1, 0, 1}``, not both 0. Points are clipped to the frame and
    exact duplicates dropped, keeping the first (so the prediction comes first).

    Args:
        prediction: ``[2]`` predicted centre.
        size: ``[2]`` target ``(w, h)``.
        rings: Number of rings (0: the prediction only).
        step: Ring spacing in target sizes.
        frame_size: ``(width, height)``.
        extra: Optional ``[M, 2]`` further centres (e.g. detections), appended.

    Returns:
        ``[P, 2]`` float64 centres, ``P ≥ 1``.
    """
    pts = [np.asarray(prediction, dtype=np.float64)]
    spacing = float(step) * float(np.max(size))
    for k in range(1, int(rings) + 1):
        for dy in (-1, 0, 1):
            for dx in (-1, 0, 1):
                if dx or dy:
                    pts.append(pts[0] + k * spacing * np.array([dx, dy], dtype=np.float64))
    if extra is not None and len(extra):
        pts.extend(np.asarray(extra, dtype=np.float64).reshape(-1, 2))
    out = np.clip(np.stack(pts), 0.0, np.asarray(frame_size, dtype=np.float64))
    _, first = np.unique(out.round(6), axis=0, return_index=True)
    return out[np.sort(first)]


# ------------------------------------------------------------------ config
@dataclass(frozen=True)
class MultiTargetConfig:
    """Settings of :class:`MultiTargetController` (``multi:`` block of ``configs/track.yaml``).

    Attributes:
        high: θ+, confidence to become tracked (hysteresis).
        low: θ−, confidence to stay tracked (``low ≤ high``).
        confidence: Score → confidence mode of :class:`ScoreConfidence` (``"raw"``, ``"relative"``).
        reference_rate: Reference averaging rate for ``"relative"``.
        process_noise: Kalman random-acceleration variance (px² / frame⁴); larger: more agile.
        measurement_noise: Kalman measurement variance (px²); larger: smoother, laggier.
        steer: Centre a steerable tracker's search on the Kalman prediction every frame.
        wide_search_rings: Probe rings around the prediction while lost (0: prediction only).
        wide_search_step: Ring spacing in target sizes.
        max_detections: Detector candidates probed per lost target per frame (nearest first).
        appearance_interval: Appearance update every this many confidently tracked frames (0: never).
        appearance_rate: Template blend weight given to ``update_template``.
        appearance_max_iou: No appearance update while the box overlaps another target's by more.
        duplicate_iou: Mutual IoU above which two tracked targets are one object.
        median_flow: Fuse a median-flow candidate into each tracked target.
        fuse_iou: IoU above which tracker and flow boxes are averaged.
        flow_weight: Trust in the flow relative to the tracker.
        flow_fb_threshold: Median-flow forward–backward error limit (px).
    """

    high: float = 0.65
    low: float = 0.55
    confidence: str = "raw"
    reference_rate: float = 0.05
    process_noise: float = 1.0
    measurement_noise: float = 4.0
    steer: bool = True
    wide_search_rings: int = 1
    wide_search_step: float = 1.0
    max_detections: int = 5
    appearance_interval: int = 0
    appearance_rate: float = 0.1
    appearance_max_iou: float = 0.0
    duplicate_iou: float = 0.5
    median_flow: bool = False
    fuse_iou: float = 0.3
    flow_weight: float = 1.0
    flow_fb_threshold: float = 1.0

    def __post_init__(self) -> None:
        Hysteresis(self.high, self.low)  # raises for θ− > θ+
        ScoreConfidence(self.confidence, self.reference_rate)
        ConstantVelocityKalman(self.process_noise, self.measurement_noise)
        problems = []
        for name in ("wide_search_rings", "max_detections", "appearance_interval"):
            if int(getattr(self, name)) < 0:
                problems.append(f"{name}={getattr(self, name)} must be >= 0")
        for name in ("appearance_rate", "appearance_max_iou", "duplicate_iou", "fuse_iou"):
            if not 0.0 <= float(getattr(self, name)) <= 1.0:
                problems.append(f"{name}={getattr(self, name)} must lie in [0, 1]")
        if not self.wide_search_step > 0 or not self.flow_weight >= 0 or not self.flow_fb_threshold > 0:
            problems.append("need wide_search_step > 0, flow_weight >= 0 and flow_fb_threshold > 0")
        if problems:
            raise ValueError("bad multi-target settings: " + "; ".join(problems))

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any] | None) -> "MultiTargetConfig":
        """Build from a dict / DictConfig, rejecting unknown keys (typos must not pass silently).

        Raises:
            ValueError: for an unknown key or a bad value.
        """
        values = dict(values or {})
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise ValueError(f"unknown multi-target setting(s) {unknown}; known: {sorted(known)}")
        return cls(**values)


# -------------------------------------------------------------- controller
@dataclass
class TargetState:
    """One target after a frame.

    Attributes:
        index: Position of the target in the ``boxes`` given to :meth:`MultiTargetController.init`.
        box: ``[4]`` float64 ``(x, y, w, h)``; the Kalman prediction (last size) while lost.
        score: Raw score of the chosen candidate (``nan`` at init).
        confidence: Confidence in ``[0, 1]`` after fusion (1 at init).
        tracked: ``True`` while tracked, ``False`` while lost.
        lost_frames: Consecutive frames lost (0 while tracked).
        source: Where the box came from: ``"init"``, ``"siamese"``, ``"fused"``, ``"flow"``,
            ``"reacquired"`` or ``"predicted"`` (lost).
    """

    index: int
    box: np.ndarray
    score: float
    confidence: float
    tracked: bool
    lost_frames: int
    source: str


@dataclass
class _Proposal:
    """One target's candidate for this frame, before the cross-target check."""

    box: np.ndarray
    score: float
    confidence: float
    source: str


class _Target:
    """Everything the controller keeps for one target."""

    def __init__(self, index: int, tracker: Tracker, config: MultiTargetConfig) -> None:
        self.index = index
        self.tracker = tracker
        # The controller refreshes templates itself, only while confident and not overlapped; a tracker's own
        # per-frame update (tracker.template_rate) would also blend in the crops it is probed at while lost.
        if hasattr(tracker, "template_rate"):
            tracker.template_rate = 0.0
        self.kalman = ConstantVelocityKalman(config.process_noise, config.measurement_noise)
        self.hysteresis = Hysteresis(config.high, config.low)
        self.confidence_of = ScoreConfidence(config.confidence, config.reference_rate)
        self.state: TargetState | None = None
        self.confident_frames = 0

    @property
    def steerable(self) -> bool:
        return callable(getattr(self.tracker, "set_search_center", None))


class MultiTargetController:
    """Track several targets, each with its own tracker, Kalman filter and tracked/lost state.

    Args:
        tracker_factory: ``() -> tracker`` with ``init(frame, box)`` and
            ``update(frame) -> ([4] box, score)``; called once per target. The
            optional ``set_search_center(center, size=None)`` and
            ``update_template(frame, box, rate)`` are used when present
            (:mod:`siamtrack.runtime.steering`); a tracker's own online
            template update (``template_rate``) is switched off, the
            controller's guarded one replaces it.
        config: :class:`MultiTargetConfig` (defaults if ``None``).
        detector: Optional ``detector(frame) -> [M, 4+]`` candidate boxes
            ``(x, y, w, h, ...)``, called at most once per frame and only while
            some target is lost; their centres are probed for re-acquisition
            (nearest to the prediction first, at the target's last size).

    Trackers without ``set_search_center`` get no steering, probing or
    detector help: while lost they keep running their own ``update``, and one
    that was marked lost as a duplicate stays on the other object, so it stays
    lost. Probing costs one ``update`` per probe (``1 + 8 · wide_search_rings``
    plus detections) per lost target and frame.

    Example::

        controller = MultiTargetController(lambda: load_tracker("exported/siamfc_alexnet"))
        controller.init(frame0, [[10, 20, 40, 40], [200, 50, 30, 60]])
        for frame in frames:
            for target in controller.update(frame):
                print(target.index, target.box, target.tracked)
    """

    def __init__(self, tracker_factory: Callable[[], Tracker], config: MultiTargetConfig | None = None,
                 detector: Detector | None = None) -> None:
        if not callable(tracker_factory):
            raise TypeError("tracker_factory must be a callable returning a new tracker")
        if detector is not None and not callable(detector):
            raise TypeError("detector must be a callable frame -> [M, 4] boxes, or None")
        self.tracker_factory = tracker_factory
        self.config = config or MultiTargetConfig()
        self.detector = detector
        self.flow = (MedianFlow(fb_threshold=self.config.flow_fb_threshold)
                     if self.config.median_flow else None)
        self._targets: list[_Target] = []
        self._prev_gray: np.ndarray | None = None

    @property
    def states(self) -> list[TargetState]:
        """The targets after the last :meth:`init` / :meth:`update`."""
        return [t.state for t in self._targets]

    @property
    def trackers(self) -> list[Tracker]:
        """The per-target trackers, in target order."""
        return [t.tracker for t in self._targets]

    # ------------------------------------------------------------------ init
    def init(self, frame: np.ndarray, boxes) -> list[TargetState]:
        """Start one tracker per box on ``frame``.

        Args:
            frame: ``[H, W, 3]`` uint8 BGR (grey accepted).
            boxes: ``K`` boxes ``(x, y, w, h)``.

        Returns:
            ``K`` :class:`TargetState` (tracked, confidence 1, score ``nan``).

        Raises:
            ValueError: for a bad frame or a malformed box list.
        """
        frame = validate_frame(frame)
        boxes = validate_boxes(boxes)
        self._targets = []
        for i, box in enumerate(boxes):
            target = _Target(i, self.tracker_factory(), self.config)
            target.tracker.init(frame, box)
            target.kalman.init(box_center(box))
            target.state = TargetState(i, box.copy(), float("nan"), 1.0, True, 0, "init")
            self._targets.append(target)
        self._prev_gray = to_gray(frame) if self.flow is not None else None
        return self.states

    # ---------------------------------------------------------------- update
    def update(self, frame: np.ndarray) -> list[TargetState]:
        """Move every target to ``frame``.

        Args:
            frame: ``[H, W, 3]`` uint8 BGR (grey accepted), same size as at init.

        Returns:
            One :class:`TargetState` per target, in init order.

        Raises:
            RuntimeError: if called before :meth:`init`.
            ValueError: for a bad frame or detector output.
        """
        if not self._targets:
            raise RuntimeError("call init(frame, boxes) before update(frame)")
        frame = validate_frame(frame)
        cfg = self.config
        height, width = frame.shape[:2]
        gray = to_gray(frame) if self.flow is not None else None
        detections: np.ndarray | None = None

        proposals: list[_Proposal] = []
        predictions: list[np.ndarray] = []
        for target in self._targets:
            prediction = np.clip(target.kalman.predict(), 0.0, (width, height))
            predictions.append(prediction)
            if target.hysteresis.tracked:
                proposals.append(self._follow(target, frame, gray, prediction))
            else:
                if detections is None:
                    detections = self._detect(frame)
                proposals.append(self._reacquire(target, frame, prediction, detections))
        self._prev_gray = gray

        # Hysteresis per target first, then the cross-target check, so a duplicate
        # cannot stay tracked just because its own confidence is high.
        tracked = np.array([t.hysteresis.step(p.confidence) for t, p in zip(self._targets, proposals)])
        resolved = resolve_duplicates(np.stack([p.box for p in proposals]),
                                      np.array([p.confidence for p in proposals]), tracked, cfg.duplicate_iou)
        for target, proposal, prediction, keep in zip(self._targets, proposals, predictions, resolved):
            if not keep:
                target.hysteresis.force_lost()
            self._commit(target, proposal, prediction, bool(keep))
        self._update_appearance(frame)
        return self.states

    def _follow(self, target: _Target, frame: np.ndarray, gray: np.ndarray | None,
                prediction: np.ndarray) -> _Proposal:
        """One tracked target: search at the prediction, optionally fuse median flow."""
        if self.config.steer and target.steerable:
            target.tracker.set_search_center(prediction)
        box, score = target.tracker.update(frame)
        box = np.asarray(box, dtype=np.float64)
        confidence = target.confidence_of(score)
        if self.flow is None or self._prev_gray is None:
            return _Proposal(box, float(score), confidence, "siamese")
        flow = self.flow.track(self._prev_gray, gray, target.state.box)
        fused, confidence, source = fuse_candidates(box, confidence, flow.box, flow.confidence,
                                                    self.config.fuse_iou, self.config.flow_weight)
        return _Proposal(fused, float(score), confidence, source)

    def _reacquire(self, target: _Target, frame: np.ndarray, prediction: np.ndarray,
                   detections: np.ndarray) -> _Proposal:
        """One lost target: probe around the prediction and at detections, keep the most confident."""
        if not target.steerable:
            box, score = target.tracker.update(frame)
            return _Proposal(np.asarray(box, dtype=np.float64), float(score), target.confidence_of(score),
                             "reacquired")
        size = target.state.box[2:]
        extra = None
        if len(detections):
            centres = box_center(detections)
            nearest = np.argsort(np.linalg.norm(centres - prediction, axis=1), kind="stable")
            extra = centres[nearest[: self.config.max_detections]]
        height, width = frame.shape[:2]
        best: _Proposal | None = None
        for centre in probe_centers(prediction, size, self.config.wide_search_rings, self.config.wide_search_step,
                                    (width, height), extra):
            target.tracker.set_search_center(centre, size)
            box, score = target.tracker.update(frame)
            probe = _Proposal(np.asarray(box, dtype=np.float64), float(score), target.confidence_of(score),
                              "reacquired")
            if best is None or probe.confidence > best.confidence:
                best = probe
        # Leave the tracker where its best probe ended, not where the last one did.
        target.tracker.set_search_center(box_center(best.box), best.box[2:])
        return best

    def _detect(self, frame: np.ndarray) -> np.ndarray:
        """The detector's boxes as ``[M, 4]`` (empty without a detector)."""
        if self.detector is None:
            return np.empty((0, 4))
        raw = np.asarray(self.detector(frame), dtype=np.float64)
        if raw.size == 0:
            return np.empty((0, 4))
        if raw.ndim != 2 or raw.shape[1] < 4:
            raise ValueError(f"detector must return [M, 4+] boxes (x, y, w, h, ...), got shape {raw.shape}")
        boxes = raw[:, :4]
        good = np.all(np.isfinite(boxes), axis=1) & (boxes[:, 2] > 0) & (boxes[:, 3] > 0)
        return boxes[good]

    def _commit(self, target: _Target, proposal: _Proposal, prediction: np.ndarray, tracked: bool) -> None:
        """Store the frame's outcome: measurement into the Kalman filter, or coast."""
        previous = target.state
        if tracked:
            centre = box_center(proposal.box)
            if not previous.tracked and np.linalg.norm(centre - prediction) > np.max(proposal.box[2:]):
                # Found again far from where the motion model expected it: the filter's
                # velocity explains nothing about this jump, so restart it here.
                target.kalman.init(centre)
            else:
                target.kalman.update(centre)
            if proposal.confidence >= self.config.high:
                target.confidence_of.commit(proposal.score)
                target.confident_frames += 1
            source = "reacquired" if not previous.tracked else proposal.source
            target.state = TargetState(target.index, proposal.box.copy(), proposal.score, proposal.confidence,
                                       True, 0, source)
            return
        # Lost: the measurement is not trusted, so neither the filter nor the reported box uses it.
        size = previous.box[2:]
        box = np.concatenate([prediction - size / 2.0, size])
        target.confident_frames = 0
        target.state = TargetState(target.index, box, proposal.score, proposal.confidence, False,
                                   previous.lost_frames + 1, "predicted")

    def _update_appearance(self, frame: np.ndarray) -> None:
        """Refresh templates of confidently tracked targets that no other target overlaps."""
        cfg = self.config
        if cfg.appearance_interval <= 0:
            return
        boxes = np.stack([t.state.box for t in self._targets])
        for i, target in enumerate(self._targets):
            state = target.state
            if not state.tracked or state.confidence < cfg.high or target.confident_frames == 0:
                continue
            if target.confident_frames % cfg.appearance_interval:
                continue
            others = np.delete(boxes, i, axis=0)
            # An overlapping neighbour would leak into the template: that is how identities swap.
            if len(others) and float(np.max(iou_xywh(state.box, others))) > cfg.appearance_max_iou:
                continue
            update_template = getattr(target.tracker, "update_template", None)
            if callable(update_template):
                update_template(frame, state.box, cfg.appearance_rate)
            else:
                target.tracker.init(frame, state.box)
