"""Colour / shape / motion feature-fusion detector with a tracking state machine (numpy + cv2 only).

Each frame:

1. **Segmentation.** The frame is thresholded in HSV (:class:`HSVRange`;
   learned from the initial box unless given), cleaned with a morphological
   opening (drops specks) and closing (fills holes and joins the pieces of a
   textured target), and its external contours are the candidates; contours
   whose area is far from the target's are dropped.
2. **Features.** Per candidate, three distances in ``[0, 1]`` (lower is
   better):

   * *shape*: mean absolute difference of the four lowest log-scaled Hu moment
     invariants of the contour (``-sign(h) log10 |h|``) from the target's,
     squashed by ``1 - exp(-d / shape_scale)``; invariant to translation,
     scale and rotation;
   * *colour*: ``1 -`` histogram intersection of the hue–value histograms
     (``cv2.calcHist`` inside the filled contour, each normalised to sum 1);
   * *motion*: ``1 - exp(-m² / (2 motion_scale²))`` with ``m`` the Mahalanobis
     distance of the candidate's centre from the constant-velocity Kalman
     prediction (:class:`~siamtrack.runtime.kalman.ConstantVelocityKalman`),
     so the gate widens by itself while the filter coasts. A region visibly
     shorter than the target along an axis (cut by an occluder or the frame
     edge) is completed to full size from its edge that agrees with the
     prediction, and its centre is that of the completed box.

3. **Discriminant.** ``D = Σ_k w_k d_k / Σ_k w_k`` with weights set by the
   state; the candidate with the lowest ``D`` over the whole frame is the
   target if ``D <= gamma``, otherwise there is no target in this frame.

4. **State machine** (:class:`TrackState`):

   * ``NO_TARGET``: static features only (shape, colour), whole image. A
     detection starts the Kalman filter → ``FOUND``.
   * ``FOUND``: fewer than ``confirm_frames`` consecutive detections; static
     features, the Kalman filter runs but is not trusted yet. A miss →
     ``NO_TARGET``; the ``confirm_frames``-th detection → ``TRACKING``.
   * ``TRACKING``: static + motion features. A miss → ``LOST``.
   * ``LOST``: colour and motion weighted up, shape down (a partly hidden
     target keeps its colour and trajectory, not its outline) for at most
     ``lost_frames`` frames; the Kalman filter coasts through misses. A
     candidate that also passes the ``TRACKING`` discriminant → ``TRACKING``;
     after ``lost_frames`` frames without that → ``NO_TARGET``.

Output convention (the eval runner refuses non-finite boxes, so "no target"
is never a NaN box): when there is no target in a frame the score is ``0.0``
and the box is the Kalman prediction in ``LOST`` (the last box in
``NO_TARGET``), at the last uncut size; otherwise the box is the detected
region's bounding rectangle (completed to full size where it looks cut) and
the score ``1 - D`` in ``[0, 1]``. The score or
:attr:`FeatureFusionDetector.state` tells the two apart; the eval's detection
view (``detection.score_threshold``) counts score-0 frames as "absent".
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field
from typing import Mapping, Sequence

import cv2
import numpy as np

from siamtrack.geometry import box_center
from siamtrack.runtime.frames import validate_frame, validate_init
from siamtrack.runtime.kalman import ConstantVelocityKalman

__all__ = ["Candidate", "FeatureFusionDetector", "HSVRange", "TrackState", "DEFAULT_WEIGHTS", "hu_signature",
           "learn_hsv_range"]


class TrackState(str, enum.Enum):
    """States of :class:`FeatureFusionDetector` (string-valued, so they print and compare as names)."""

    NO_TARGET = "NO_TARGET"
    FOUND = "FOUND"
    TRACKING = "TRACKING"
    LOST = "LOST"


#: (shape, colour, motion) weights of the discriminant per state.
DEFAULT_WEIGHTS: dict[TrackState, tuple[float, float, float]] = {
    TrackState.NO_TARGET: (1.0, 1.0, 0.0),
    TrackState.FOUND: (1.0, 1.0, 0.0),
    TrackState.TRACKING: (1.0, 1.0, 1.0),
    TrackState.LOST: (0.5, 2.0, 2.0),
}

_HUE_MAX = 180  # OpenCV 8-bit hue range: 0..179
_HU_FLOOR = 1e-12


# ------------------------------------------------------------------------------------- colour
@dataclass(frozen=True)
class HSVRange:
    """An HSV box on OpenCV's 8-bit scale (H in 0..179, S and V in 0..255), bounds inclusive.

    ``lower[0] > upper[0]`` means a hue range that wraps through red
    (e.g. ``170..10``).
    """

    lower: tuple[int, int, int]
    upper: tuple[int, int, int]

    def __post_init__(self) -> None:
        for name, vals in (("lower", self.lower), ("upper", self.upper)):
            if len(vals) != 3:
                raise ValueError(f"HSVRange.{name} must have 3 values (H, S, V), got {vals!r}")
            h, s, v = (int(x) for x in vals)
            if not (0 <= h < _HUE_MAX and 0 <= s <= 255 and 0 <= v <= 255):
                raise ValueError(f"HSVRange.{name} {vals!r} out of range (H 0..179, S and V 0..255)")
        if self.lower[1] > self.upper[1] or self.lower[2] > self.upper[2]:
            raise ValueError(f"HSVRange lower S/V must not exceed upper, got {self.lower} and {self.upper}")

    def mask(self, hsv: np.ndarray) -> np.ndarray:
        """``[H, W]`` uint8 mask (255 inside the range) of an ``[H, W, 3]`` uint8 HSV image."""
        lo, hi = np.array(self.lower, np.uint8), np.array(self.upper, np.uint8)
        if lo[0] <= hi[0]:
            return cv2.inRange(hsv, lo, hi)
        # Wrapping hue: [lo_h, 179] ∪ [0, hi_h].
        a = cv2.inRange(hsv, lo, np.array([_HUE_MAX - 1, hi[1], hi[2]], np.uint8))
        b = cv2.inRange(hsv, np.array([0, lo[1], lo[2]], np.uint8), hi)
        return cv2.bitwise_or(a, b)


def _box_mask(shape: tuple[int, int], box: np.ndarray) -> np.ndarray:
    """``[H, W]`` bool mask of the pixels whose centres lie inside ``box`` ``(x, y, w, h)``."""
    h, w = shape
    x0, y0 = int(np.clip(np.ceil(box[0] - 0.5), 0, w)), int(np.clip(np.ceil(box[1] - 0.5), 0, h))
    x1, y1 = int(np.clip(np.ceil(box[0] + box[2] - 0.5), 0, w)), int(np.clip(np.ceil(box[1] + box[3] - 0.5), 0, h))
    mask = np.zeros((h, w), bool)
    mask[y0:y1, x0:x1] = True
    return mask


def learn_hsv_range(hsv: np.ndarray, box: np.ndarray, hue_tolerance: int = 10, min_saturation: int = 40,
                    min_value: int = 40, achromatic_fraction: float = 0.25,
                    value_tolerance: int = 40) -> HSVRange:
    """HSV range of the target: its most *discriminative* dominant hue, from the initial box.

    Hues are histogrammed (30 bins of 6) over the saturated, not-too-dark
    pixels inside the box and in the ring around it (the box grown 2× minus
    the box). The chosen bin maximises ``p_in² / (p_in + p_ring)``: frequent on
    the target and rare around it, so a target hue shared with the background
    loses to one that is not. The range is that bin's centre ±
    ``hue_tolerance``; S and V lower bounds are half the median S and V of the
    matching target pixels (at least ``min_saturation`` / ``min_value``).
    A target with fewer than ``achromatic_fraction`` saturated pixels is
    treated as grey: any hue, low saturation, V within ``value_tolerance`` of
    its median.

    Args:
        hsv: ``[H, W, 3]`` uint8 HSV frame.
        box: ``[4]`` target box ``(x, y, w, h)``.

    Returns:
        The :class:`HSVRange`.
    """
    shape = hsv.shape[:2]
    inside = _box_mask(shape, box)
    cx, cy = box_center(box)
    ring = _box_mask(shape, np.array([cx - box[2], cy - box[3], 2 * box[2], 2 * box[3]])) & ~inside
    hue, sat, val = hsv[..., 0].astype(int), hsv[..., 1].astype(int), hsv[..., 2].astype(int)
    chroma = (sat >= min_saturation) & (val >= min_value)
    n_in = max(int(inside.sum()), 1)
    if (chroma & inside).sum() < achromatic_fraction * n_in:
        v_med = int(np.median(val[inside])) if inside.any() else 128
        return HSVRange((0, 0, max(0, v_med - value_tolerance)),
                        (_HUE_MAX - 1, max(min_saturation, 1) - 1, min(255, v_med + value_tolerance)))
    bins = 30
    width = _HUE_MAX // bins
    h_in = np.bincount(hue[chroma & inside] // width, minlength=bins).astype(float) / n_in
    h_ring = np.bincount(hue[chroma & ring] // width, minlength=bins).astype(float) / max(int(ring.sum()), 1)
    score = h_in * h_in / (h_in + h_ring + 1e-9)
    centre = int(np.argmax(score)) * width + width // 2
    lo_h, hi_h = (centre - hue_tolerance) % _HUE_MAX, (centre + hue_tolerance) % _HUE_MAX
    # Pixels of the target within the (circular) hue range set the S and V floors.
    dist = np.abs((hue - centre + _HUE_MAX // 2) % _HUE_MAX - _HUE_MAX // 2)
    match = inside & chroma & (dist <= hue_tolerance)
    s_lo = max(min_saturation, int(np.median(sat[match])) // 2) if match.any() else min_saturation
    v_lo = max(min_value, int(np.median(val[match])) // 2) if match.any() else min_value
    return HSVRange((lo_h, s_lo, v_lo), (hi_h, 255, 255))


# -------------------------------------------------------------------------------------- shape
def hu_signature(contour: np.ndarray) -> np.ndarray:
    """Four lowest Hu moment invariants of a contour, log-scaled.

    The raw invariants span many orders of magnitude, so each ``h`` becomes
    ``-sign(h) · log10(|h|)`` (sign of 0 taken as +), which puts them on
    comparable scales; they stay invariant to translation, scale and rotation.
    ``|h|`` is floored at ``1e-12`` (so values are at most 12): invariants that
    vanish for symmetric shapes (a disc's last three) would otherwise give
    unbounded, noise-driven logarithms.

    Args:
        contour: ``[N, 1, 2]`` int32 contour from ``cv2.findContours``.

    Returns:
        ``[4]`` float64.
    """
    hu = cv2.HuMoments(cv2.moments(contour)).reshape(-1)[:4]
    # The floor bounds the (noise-dominated) log of invariants that vanish for symmetric shapes.
    return -np.where(hu < 0, -1.0, 1.0) * np.log10(np.maximum(np.abs(hu), _HU_FLOOR))


@dataclass
class Candidate:
    """One segmented region and its features.

    Attributes:
        box: ``[4]`` bounding rectangle ``(x, y, w, h)`` (pixel ``i`` covers ``[i, i + 1)``).
        centroid: ``[2]`` area centroid ``(x, y)`` in continuous coordinates.
        area: Contour area in pixels².
        hu: ``[4]`` log-scaled Hu moments (:func:`hu_signature`).
        hist: ``[hue_bins, value_bins]`` float32 hue–value histogram, sums to 1.
        distances: ``[3]`` (shape, colour, motion) distances in ``[0, 1]``.
        discriminant: Weighted mean of ``distances`` (lower is better).
        centre: ``[2]`` target centre the region implies, completed to full
            size if it looks cut (:meth:`FeatureFusionDetector._complete`).
        full_box: ``[4]`` box of that full-size target.
    """

    box: np.ndarray
    centroid: np.ndarray
    area: float
    hu: np.ndarray
    hist: np.ndarray
    distances: np.ndarray = field(default_factory=lambda: np.zeros(3))
    discriminant: float = float("inf")
    centre: np.ndarray | None = None
    full_box: np.ndarray | None = None


# ------------------------------------------------------------------------------------ detector
class FeatureFusionDetector:
    """Single-target detector fusing colour, shape and motion features, with a state machine.

    See the module docstring for the algorithm and the output convention.

    Args:
        hsv_range: Fixed segmentation range (an :class:`HSVRange` or a pair
            ``((h, s, v), (h, s, v))``); ``None`` learns it from the initial
            box (:func:`learn_hsv_range`).
        hue_tolerance: Half-width of the learned hue range (OpenCV hue units, 0..179).
        open_size, close_size: Sides of the elliptical opening / closing
            kernels in pixels; ``None`` scales them with the initial target
            (5 % and 20 % of its shorter side, at least 3).
        hue_bins, value_bins: Hue–value histogram bins.
        gamma: Discriminant threshold Γ: no target when the best ``D > gamma``.
        confirm_frames: ``n``: consecutive detections before ``TRACKING``
            (the initial box counts as the first).
        lost_frames: ``m``: frames spent in ``LOST`` before ``NO_TARGET``.
        weights: Per-state ``(shape, colour, motion)`` weights, merged over
            :data:`DEFAULT_WEIGHTS` (keys: :class:`TrackState` or their names).
        shape_scale: Hu distance at which the shape term reaches ``1 - 1/e``.
        motion_scale: Mahalanobis distance at which the motion term reaches ``1 - e^-1/2``.
        area_range: Candidate area relative to the target's must lie in this
            ``(low, high)`` interval to be considered.
        model_lr: Learning rate of the colour histogram, Hu signature and area
            models, applied on confident ``TRACKING`` detections (``D < gamma / 2``).
        process_noise, measurement_noise: Kalman noises (see
            :class:`~siamtrack.runtime.kalman.ConstantVelocityKalman`); a
            partly hidden detection gets a larger measurement noise (:meth:`_measure`).
        occlusion_area: While tracked, a detection whose width or height is
            below this fraction of the remembered full size is taken as cut
            by an occluder on that axis and completed to full size
            (:meth:`_complete`).
        whole_shape: The full size is remembered from detections whose shape
            distance is at most this (an outline cut by an occluder changes
            its Hu moments long before its box shrinks much).
        search_factor: Outside ``NO_TARGET``, search a window this many target
            sizes wide around the Kalman prediction (plus its uncertainty);
            ``None`` always searches the whole frame.
        max_candidates: Keep at most this many largest contours (bounds the cost in clutter).

    Raises:
        ValueError: for out-of-range parameters.
    """

    def __init__(self, hsv_range: HSVRange | Sequence | None = None, hue_tolerance: int = 10,
                 open_size: int | None = None, close_size: int | None = None, hue_bins: int = 16,
                 value_bins: int = 8, gamma: float = 0.45, confirm_frames: int = 5, lost_frames: int = 15,
                 weights: Mapping[TrackState | str, Sequence[float]] | None = None, shape_scale: float = 0.5,
                 motion_scale: float = 3.0, area_range: tuple[float, float] = (0.2, 5.0), model_lr: float = 0.05,
                 process_noise: float = 1.0, measurement_noise: float = 4.0, occlusion_area: float = 0.9,
                 whole_shape: float = 0.3,
                 search_factor: float | None = 3.0, max_candidates: int = 50) -> None:
        if hsv_range is not None and not isinstance(hsv_range, HSVRange):
            lower, upper = hsv_range
            hsv_range = HSVRange(tuple(int(v) for v in lower), tuple(int(v) for v in upper))
        if not 0 < hue_tolerance < _HUE_MAX // 2:
            raise ValueError(f"hue_tolerance must be in 1..89, got {hue_tolerance}")
        for name, size in (("open_size", open_size), ("close_size", close_size)):
            if size is not None and (int(size) != size or size < 1):
                raise ValueError(f"{name} must be a positive integer or None, got {size!r}")
        if hue_bins < 1 or value_bins < 1:
            raise ValueError(f"hue_bins and value_bins must be >= 1, got {hue_bins}, {value_bins}")
        if not 0.0 < gamma <= 1.0:
            raise ValueError(f"gamma must be in (0, 1] (distances are in [0, 1]), got {gamma}")
        if confirm_frames < 1 or lost_frames < 0:
            raise ValueError(f"confirm_frames must be >= 1 and lost_frames >= 0, got {confirm_frames}, {lost_frames}")
        if not (shape_scale > 0 and motion_scale > 0):
            raise ValueError(f"shape_scale and motion_scale must be > 0, got {shape_scale}, {motion_scale}")
        if not 0 < area_range[0] < 1 < area_range[1]:
            raise ValueError(f"area_range must be (low < 1, high > 1) with low > 0, got {area_range}")
        if not 0.0 <= model_lr <= 1.0:
            raise ValueError(f"model_lr must be in [0, 1], got {model_lr}")
        if not 0.0 < occlusion_area <= 1.0:
            raise ValueError(f"occlusion_area must be in (0, 1], got {occlusion_area}")
        if not 0.0 <= whole_shape <= 1.0:
            raise ValueError(f"whole_shape must be in [0, 1], got {whole_shape}")
        self.hsv_range = hsv_range
        self.hue_tolerance = int(hue_tolerance)
        self.open_size, self.close_size = open_size, close_size
        self.hue_bins, self.value_bins = int(hue_bins), int(value_bins)
        self.gamma = float(gamma)
        self.confirm_frames, self.lost_frames = int(confirm_frames), int(lost_frames)
        self.weights = self._merge_weights(weights)
        self.shape_scale, self.motion_scale = float(shape_scale), float(motion_scale)
        self.area_range = (float(area_range[0]), float(area_range[1]))
        self.model_lr = float(model_lr)
        self.process_noise, self.measurement_noise = float(process_noise), float(measurement_noise)
        self.occlusion_area = float(occlusion_area)
        self.whole_shape = float(whole_shape)
        if search_factor is not None and not search_factor >= 1.0:
            raise ValueError(f"search_factor must be >= 1 or None, got {search_factor}")
        self.search_factor = None if search_factor is None else float(search_factor)
        self.max_candidates = int(max_candidates)
        #: Current state of the machine.
        self.state = TrackState.NO_TARGET
        #: Candidates of the last frame, best first (for inspection).
        self.candidates: list[Candidate] = []
        self._range: HSVRange | None = None
        self._kalman: ConstantVelocityKalman | None = None
        self._box: np.ndarray | None = None  # [4] last reported box
        self._size: np.ndarray | None = None  # [2] last uncut box size (w, h)
        self._count = 0  # consecutive detections (FOUND) or frames spent LOST
        self._model_hu: np.ndarray | None = None
        self._model_hist: np.ndarray | None = None
        self._model_area = 0.0

    @staticmethod
    def _merge_weights(weights) -> dict[TrackState, np.ndarray]:
        out = {state: np.asarray(w, dtype=np.float64) for state, w in DEFAULT_WEIGHTS.items()}
        for key, w in (weights or {}).items():
            try:
                state = TrackState(key if isinstance(key, str) else key.value)
            except ValueError:
                raise ValueError(f"unknown state {key!r} in weights; states: {[s.value for s in TrackState]}") from None
            w = np.asarray(w, dtype=np.float64).reshape(-1)
            if w.shape != (3,) or np.any(w < 0) or not w.sum() > 0:
                raise ValueError(f"weights[{state.value}] must be 3 non-negative numbers (shape, colour, motion) "
                                 f"with a positive sum, got {w.tolist()}")
            out[state] = w
        return out

    # --------------------------------------------------------------------------- features
    def _segment(self, hsv: np.ndarray) -> np.ndarray:
        """``[H, W]`` uint8 cleaned foreground mask of the target's colour."""
        mask = self._range.mask(hsv)
        mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, self._open_kernel)
        return cv2.morphologyEx(mask, cv2.MORPH_CLOSE, self._close_kernel)

    def _histogram(self, hsv: np.ndarray, contour: np.ndarray, rect: tuple[int, int, int, int]) -> np.ndarray:
        """Hue–value histogram inside the filled ``contour`` (computed on its bounding ``rect`` only)."""
        x, y, w, h = rect
        region = np.zeros((h, w), np.uint8)
        cv2.drawContours(region, [contour - np.array([x, y], np.int32)], -1, 255, thickness=cv2.FILLED)
        hist = cv2.calcHist([hsv[y:y + h, x:x + w]], [0, 2], region, [self.hue_bins, self.value_bins],
                            [0, _HUE_MAX, 0, 256])
        total = float(hist.sum())
        return hist / total if total > 0 else hist

    def _candidates(self, hsv: np.ndarray, window: tuple[int, int, int, int] | None = None) -> list[Candidate]:
        """Segment ``hsv`` and describe every region whose area is plausible for the target.

        Args:
            hsv: ``[H, W, 3]`` uint8 HSV frame.
            window: ``(x0, y0, x1, y1)`` pixel bounds to search (exclusive
                ends), or ``None`` for the whole frame. A region of target
                colour that runs past the window is cut at its border, which
                keeps a target touching a large same-coloured background
                region separable from it.
        """
        x0, y0, x1, y1 = window if window is not None else (0, 0, hsv.shape[1], hsv.shape[0])
        if x1 <= x0 or y1 <= y0:
            return []
        mask = self._segment(hsv[y0:y1, x0:x1])
        contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE, offset=(x0, y0))
        lo, hi = self.area_range[0] * self._model_area, self.area_range[1] * self._model_area
        out = []
        for contour in contours:
            m = cv2.moments(contour)
            area = float(m["m00"])
            if not lo <= area <= hi:
                continue
            rect = cv2.boundingRect(contour)
            # Contour points are pixel indices (centres at i + 0.5 in siamtrack coordinates).
            centroid = np.array([m["m10"] / area + 0.5, m["m01"] / area + 0.5])
            out.append(Candidate(box=np.asarray(rect, dtype=np.float64), centroid=centroid, area=area,
                                 hu=hu_signature(contour), hist=self._histogram(hsv, contour, rect)))
        out.sort(key=lambda c: -c.area)
        return out[:self.max_candidates]

    def _distances(self, cand: Candidate, use_motion: bool) -> np.ndarray:
        """``[3]`` (shape, colour, motion) distances of a candidate to the target model.

        Motion uses ``cand.centre``: a region cut by an occluder is judged by
        where its whole would be, not by its centroid.
        """
        d_shape = 1.0 - np.exp(-np.mean(np.abs(cand.hu - self._model_hu)) / self.shape_scale)
        d_colour = 1.0 - float(np.minimum(cand.hist, self._model_hist).sum())
        d_motion = 0.0
        if use_motion and self._kalman is not None and self._kalman.initialized:
            m = self._kalman.mahalanobis(cand.centre)
            d_motion = 1.0 - np.exp(-0.5 * (m / self.motion_scale) ** 2)
        return np.clip(np.array([d_shape, d_colour, d_motion]), 0.0, 1.0)

    def _score(self, cands: list[Candidate], state: TrackState) -> Candidate | None:
        """Discriminants under ``state``'s weights; the best candidate, or ``None`` if there are none."""
        w = self.weights[state]
        for c in cands:
            c.discriminant = float(w @ c.distances / w.sum())
        return min(cands, key=lambda c: c.discriminant) if cands else None

    # --------------------------------------------------------------------------- protocol
    def init(self, frame: np.ndarray, box) -> None:
        """Learn the target's colour range, shape and colour models from ``box``; start ``FOUND``.

        The region of the segmented initial frame that overlaps ``box`` most is
        the target's model (the box rectangle itself if none does).

        Args:
            frame: ``[H, W, 3]`` uint8 BGR (or ``[H, W]`` grey).
            box: ``(x, y, w, h)`` initial target box.

        Raises:
            ValueError: for a bad frame or box, or a box wholly outside the frame.
        """
        frame, box = validate_init(frame, box)
        hsv = cv2.cvtColor(frame, cv2.COLOR_BGR2HSV)
        self._range = self.hsv_range or learn_hsv_range(hsv, box, self.hue_tolerance)
        short = float(min(box[2], box[3]))
        open_size = self.open_size or max(3, int(round(0.05 * short)) | 1)
        close_size = self.close_size or max(3, int(round(0.2 * short)) | 1)
        self._open_kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (open_size, open_size))
        self._close_kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (close_size, close_size))
        # Only the box (grown by 10 %) describes the target: a same-coloured background region
        # touching it must not become part of the model.
        grown = np.concatenate([box_center(box) - 0.55 * box[2:], 1.1 * box[2:]])
        contour = self._init_contour(self._segment(hsv) * _box_mask(hsv.shape[:2], grown), box)
        rect = cv2.boundingRect(contour)
        self._model_hu = hu_signature(contour)
        self._model_hist = self._histogram(hsv, contour, rect)
        self._model_area = max(float(cv2.contourArea(contour)), 1.0)
        self._box = box.copy()
        self._size = box[2:].copy()
        self._kalman = ConstantVelocityKalman(self.process_noise, self.measurement_noise)
        self._kalman.init(box_center(box))
        self.state, self._count = TrackState.FOUND, 1
        self.candidates = []

    @staticmethod
    def _init_contour(mask: np.ndarray, box: np.ndarray) -> np.ndarray:
        """The contour of ``mask`` with the most pixels inside ``box`` (else the box outline)."""
        inside = _box_mask(mask.shape, box).astype(np.uint8)
        contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        best, best_overlap = None, 0
        for contour in contours:
            x, y, w, h = cv2.boundingRect(contour)
            region = np.zeros((h, w), np.uint8)
            cv2.drawContours(region, [contour - np.array([x, y], np.int32)], -1, 1, thickness=cv2.FILLED)
            overlap = int((region & inside[y:y + h, x:x + w]).sum())
            if overlap > best_overlap:
                best, best_overlap = contour, overlap
        if best is not None and best_overlap >= 0.1 * box[2] * box[3]:
            return best
        x0, y0 = int(np.floor(box[0])), int(np.floor(box[1]))
        x1, y1 = int(np.ceil(box[0] + box[2])) - 1, int(np.ceil(box[1] + box[3])) - 1
        return np.array([[[x0, y0]], [[x1, y0]], [[x1, y1]], [[x0, y1]]], np.int32)

    def update(self, frame: np.ndarray) -> tuple[np.ndarray, float]:
        """Detect the target in ``frame`` and step the state machine.

        Args:
            frame: ``[H, W, 3]`` uint8 BGR (or ``[H, W]`` grey).

        Returns:
            ``([4] float64 xywh, score in [0, 1])``; score 0 means no target in
            this frame (then the box is the Kalman prediction while ``LOST``,
            else the last box).
        """
        if self._range is None or self._box is None:
            raise RuntimeError("FeatureFusionDetector.update called before init")
        hsv = cv2.cvtColor(validate_frame(frame), cv2.COLOR_BGR2HSV)
        tracked = self.state in (TrackState.TRACKING, TrackState.LOST)
        predicted = self._kalman.predict() if self._kalman.initialized else None
        cands = self._candidates(hsv, self._search_window(hsv.shape[:2], predicted))
        for c in cands:
            c.centre, c.full_box = self._complete(c, predicted if tracked else None)
            c.distances = self._distances(c, use_motion=tracked)
        best = self._score(cands, self.state)
        hit = best is not None and best.discriminant <= self.gamma
        if self.state is TrackState.LOST and hit:
            # Back to TRACKING only if the candidate passes the ordinary discriminant too
            # (the target is fully visible again); otherwise ride on colour + motion.
            strict = self.weights[TrackState.TRACKING]
            back = float(strict @ best.distances / strict.sum()) <= self.gamma
        else:
            back = False
        self._step(hit, back)
        # A LOST target that runs out of frames on a detection is still given up on this frame.
        hit = hit and self.state is not TrackState.NO_TARGET
        score = 1.0 - best.discriminant if hit else 0.0
        if hit:
            self._box = best.full_box.copy()
            self._measure(best, best.centre)
            if best.distances[0] <= self.whole_shape:  # its outline is intact: remember its size
                self._size = best.box[2:].copy()
            if self.state is TrackState.TRACKING and best.discriminant < 0.5 * self.gamma:
                self._adapt(best)
        elif self.state is TrackState.LOST and predicted is not None:
            self._box = np.concatenate([predicted - self._size / 2.0, self._size])
        self.candidates = sorted(cands, key=lambda c: c.discriminant)
        return self._box.copy(), float(np.clip(score, 0.0, 1.0))

    def _search_window(self, shape: tuple[int, int], predicted: np.ndarray | None) -> tuple[int, int, int, int] | None:
        """``(x0, y0, x1, y1)`` search bounds around the prediction, or ``None`` (whole frame).

        ``NO_TARGET`` (and a disabled ``search_factor``) search everywhere;
        otherwise the window is ``search_factor`` target sizes wide plus three
        standard deviations of the prediction on each side, so it grows while
        the Kalman filter coasts through ``LOST``.
        """
        if self.search_factor is None or predicted is None or self.state is TrackState.NO_TARGET:
            return None
        sigma = np.sqrt(np.diag(self._kalman.innovation_covariance()))
        half = self.search_factor * self._size / 2.0 + 3.0 * sigma
        h, w = shape
        x0, y0 = (int(np.clip(np.floor(v), 0, lim)) for v, lim in zip(predicted - half, (w, h)))
        x1, y1 = (int(np.clip(np.ceil(v), 0, lim)) for v, lim in zip(predicted + half, (w, h)))
        if x1 - x0 < 1 or y1 - y0 < 1:  # predicted off-frame: nothing to search
            return (0, 0, 0, 0)
        return x0, y0, x1, y1

    def _complete(self, cand: Candidate, predicted: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        """Full-size centre and box of a detection that may be cut by an occluder or the frame edge.

        Along an axis where the region is visibly shorter than the remembered
        full size, one of its two edges is probably the target's true edge and
        the other the occluder's: the centre is put half a full size inside
        the edge whose hypothesis lies closer to the Kalman prediction. An
        uncut axis keeps the bounding box centre, which, unlike the area
        centroid, does not move when an occluder bites into a corner without
        shortening the extent.

        Returns:
            ``(centre [2], box [4])``.
        """
        centre = box_center(cand.box)
        size = cand.box[2:].copy()
        if predicted is None:
            return centre, cand.box.copy()
        for a in (0, 1):
            full = self._size[a]
            if size[a] < self.occlusion_area * full:
                lo, hi = cand.box[a], cand.box[a] + cand.box[2 + a]
                hyp = np.array([lo + full / 2.0, hi - full / 2.0])
                centre[a] = hyp[int(np.argmin(np.abs(hyp - predicted[a])))]
                size[a] = full
        return centre, np.concatenate([centre - size / 2.0, size])

    def _measure(self, cand: Candidate, centre: np.ndarray) -> None:
        """Feed a detection's ``centre`` to the Kalman filter (starting it after ``NO_TARGET``).

        A region smaller than the target model is probably partly hidden and
        even the completed centre (:meth:`_complete`) is a guess, wrong by up
        to ``(1 - r) · L / 2`` for a visible area fraction ``r`` and target side
        ``L = sqrt(area)``; that error is added to the measurement variance so a
        target sliding behind an occluder does not drag the velocity estimate
        off just before the filter has to coast on it.
        """
        if not self._kalman.initialized:
            self._kalman.init(centre)
            return
        r = min(1.0, cand.area / self._model_area)
        bias = (1.0 - r) * np.sqrt(self._model_area) / 2.0
        self._kalman.update(centre, measurement_noise=self.measurement_noise + bias * bias)

    def _step(self, hit: bool, back: bool) -> None:
        """Advance the state machine after one frame (``hit``: a target was detected)."""
        state = self.state
        if state is TrackState.NO_TARGET:
            if hit:
                self.state, self._count = TrackState.FOUND, 1
                if self._count >= self.confirm_frames:
                    self.state = TrackState.TRACKING
        elif state is TrackState.FOUND:
            if not hit:
                self._to_no_target()
            else:
                self._count += 1
                if self._count >= self.confirm_frames:
                    self.state = TrackState.TRACKING
        elif state is TrackState.TRACKING:
            if not hit:
                self.state, self._count = TrackState.LOST, 1
                if self._count > self.lost_frames:
                    self._to_no_target()
        elif state is TrackState.LOST:
            if back:
                self.state, self._count = TrackState.TRACKING, 0
            else:
                self._count += 1
                if self._count > self.lost_frames:
                    self._to_no_target()

    def _to_no_target(self) -> None:
        """Enter ``NO_TARGET``: forget the trajectory (the next detection starts a fresh filter)."""
        self.state, self._count = TrackState.NO_TARGET, 0
        self._kalman = ConstantVelocityKalman(self.process_noise, self.measurement_noise)

    def _adapt(self, cand: Candidate) -> None:
        """Blend a confident detection into the colour, shape and area models."""
        r = self.model_lr
        self._model_hist = (1.0 - r) * self._model_hist + r * cand.hist
        self._model_hu = (1.0 - r) * self._model_hu + r * cand.hu
        self._model_area = (1.0 - r) * self._model_area + r * cand.area
