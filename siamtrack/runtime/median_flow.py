"""Median-flow box tracking with pyramidal Lucas–Kanade optical flow (Kalal et al. 2010), numpy + cv2.

Per frame pair (:meth:`MedianFlow.track`):

1. lay a ``grid × grid`` lattice of points over the box (cell centres);
2. track them forward ``prev → curr`` and back ``curr → prev`` with
   ``cv2.calcOpticalFlowPyrLK``; the forward–backward (FB) error of a point is
   the distance between where it started and where the backward track ends.
   A point that LK lost either way, that left the frame, or whose FB error
   exceeds ``fb_threshold`` is rejected (occluded, textureless or ambiguous
   points do not come back to where they started);
3. the box moves by the median displacement of the surviving points and is
   scaled about its centre by the median ratio of pairwise distances
   ``‖q_i − q_j‖ / ‖p_i − p_j‖`` over surviving pairs.

The confidence is the fraction of grid points that survived; the track fails
(no box, confidence 0) when the median FB error of the LK-tracked points
exceeds ``fb_threshold`` or fewer than ``min_points`` points survive.

Boxes are ``(x, y, w, h)`` in the continuous coordinates of
:mod:`siamtrack.geometry` (pixel ``i`` covers ``[i, i + 1)``); cv2 puts pixel
centres at integers, hence the half-pixel shifts around the LK calls.
"""

from __future__ import annotations

from dataclasses import dataclass
from itertools import combinations

import cv2
import numpy as np

from siamtrack.geometry import validate_box
from siamtrack.runtime.frames import validate_frame

__all__ = ["FlowResult", "MedianFlow", "grid_points", "to_gray"]


def to_gray(frame: np.ndarray) -> np.ndarray:
    """``[H, W, 3]`` BGR (or grey) uint8 frame → ``[H, W]`` uint8 grey."""
    return cv2.cvtColor(validate_frame(frame), cv2.COLOR_BGR2GRAY)


def grid_points(box, grid: int) -> np.ndarray:
    """``grid × grid`` points at the cell centres of ``box``.

    Args:
        box: ``(x, y, w, h)``.
        grid: Points per side (>= 2).

    Returns:
        ``[grid², 2]`` float32 ``(x, y)`` in continuous image coordinates, row-major.
    """
    x, y, w, h = validate_box(box)
    steps = (np.arange(grid) + 0.5) / grid
    gx, gy = np.meshgrid(x + steps * w, y + steps * h)
    return np.stack([gx.ravel(), gy.ravel()], axis=1).astype(np.float32)


@dataclass
class FlowResult:
    """What one :meth:`MedianFlow.track` call found.

    Attributes:
        box: ``[4]`` float64 ``(x, y, w, h)`` in the new frame, or ``None`` when the track failed.
        confidence: Fraction of grid points that survived, in ``[0, 1]`` (0 on failure).
        points: ``[N, 2]`` float32 grid points in the previous frame.
        tracked: ``[N, 2]`` float32 their forward-tracked positions in the new frame.
        fb_error: ``[N]`` float32 forward–backward error in pixels (``inf`` where LK lost the point).
        inliers: ``[N]`` bool, the points used for the median displacement and scale.
        displacement: ``[2]`` float64 median ``(dx, dy)`` of the inliers (zeros on failure).
        scale: Median pairwise scale change of the inliers (1 on failure).
    """

    box: np.ndarray | None
    confidence: float
    points: np.ndarray
    tracked: np.ndarray
    fb_error: np.ndarray
    inliers: np.ndarray
    displacement: np.ndarray
    scale: float

    @property
    def ok(self) -> bool:
        """Whether the track produced a box."""
        return self.box is not None


class MedianFlow:
    """Median-flow tracker: LK on a point grid, FB-error filtering, median motion and scale.

    Usable stand-alone through the tracker protocol (:meth:`init` /
    :meth:`update`) or, statelessly, through :meth:`track` on two grey frames
    (what :class:`~siamtrack.runtime.multi.MultiTargetController` does, so one
    grey conversion serves all targets).

    Args:
        grid: Points per box side (``grid²`` points in all), >= 2.
        window: LK window side in pixels (odd, >= 3).
        max_level: LK pyramid levels above the base image (>= 0).
        fb_threshold: Largest accepted forward–backward error in pixels (> 0).
        min_points: Fewest surviving points for a valid track (>= 2; the scale
            needs a pair).

    Raises:
        ValueError: for out-of-range settings.
    """

    def __init__(self, grid: int = 10, window: int = 15, max_level: int = 2, fb_threshold: float = 1.0,
                 min_points: int = 8) -> None:
        if int(grid) < 2:
            raise ValueError(f"grid must be >= 2, got {grid}")
        if int(window) < 3 or int(window) % 2 == 0:
            raise ValueError(f"window must be an odd number >= 3, got {window}")
        if int(max_level) < 0:
            raise ValueError(f"max_level must be >= 0, got {max_level}")
        if not (np.isfinite(fb_threshold) and fb_threshold > 0):
            raise ValueError(f"fb_threshold must be a positive number of pixels, got {fb_threshold}")
        if int(min_points) < 2:
            raise ValueError(f"min_points must be >= 2, got {min_points}")
        self.grid = int(grid)
        self.window = int(window)
        self.max_level = int(max_level)
        self.fb_threshold = float(fb_threshold)
        self.min_points = int(min_points)
        self._criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 30, 0.01)
        self._gray: np.ndarray | None = None
        self._box: np.ndarray | None = None

    # ------------------------------------------------------------- stateless
    def track(self, prev_gray: np.ndarray, gray: np.ndarray, box) -> FlowResult:
        """Carry ``box`` from ``prev_gray`` into ``gray``.

        Args:
            prev_gray: ``[H, W]`` uint8 previous frame.
            gray: ``[H, W]`` uint8 current frame (same size).
            box: ``(x, y, w, h)`` in ``prev_gray``.

        Returns:
            A :class:`FlowResult`.

        Raises:
            ValueError: for frames that are not equal-sized 2-D uint8 arrays, or a bad box.
        """
        for name, image in (("prev_gray", prev_gray), ("gray", gray)):
            if not isinstance(image, np.ndarray) or image.ndim != 2 or image.dtype != np.uint8:
                raise ValueError(f"{name} must be a [H, W] uint8 grey image, got "
                                 f"{getattr(image, 'shape', type(image))} {getattr(image, 'dtype', '')}")
        if prev_gray.shape != gray.shape:
            raise ValueError(f"frames differ in size: {prev_gray.shape} vs {gray.shape}")
        box = validate_box(box)
        points = grid_points(box, self.grid)
        n = len(points)
        lk = dict(winSize=(self.window, self.window), maxLevel=self.max_level, criteria=self._criteria)
        start = points - 0.5  # cv2 pixel centres sit at integers
        fwd, st_f, _ = cv2.calcOpticalFlowPyrLK(prev_gray, gray, start.reshape(-1, 1, 2), None, **lk)
        bwd, st_b, _ = cv2.calcOpticalFlowPyrLK(gray, prev_gray, fwd, None, **lk)
        fwd, bwd = fwd.reshape(n, 2), bwd.reshape(n, 2)
        tracked = (fwd + 0.5).astype(np.float32)
        height, width = gray.shape
        inside = np.all((tracked >= 0) & (tracked <= (width, height)), axis=1)
        lk_ok = st_f.ravel().astype(bool) & st_b.ravel().astype(bool) & inside & np.all(np.isfinite(fwd), axis=1)
        fb_error = np.full(n, np.inf, np.float32)
        fb_error[lk_ok] = np.linalg.norm(bwd[lk_ok] - start[lk_ok], axis=1)
        inliers = lk_ok & (fb_error <= self.fb_threshold)

        failed = FlowResult(None, 0.0, points, tracked, fb_error, inliers, np.zeros(2), 1.0)
        # Most points bouncing back far from where they started: the motion is not
        # trustworthy even if a few points agree by chance.
        if not lk_ok.any() or float(np.median(fb_error[lk_ok])) > self.fb_threshold:
            return failed
        if int(inliers.sum()) < self.min_points:
            return failed
        p, q = points[inliers].astype(np.float64), tracked[inliers].astype(np.float64)
        displacement = np.median(q - p, axis=0)
        scale = self._median_scale(p, q)
        if not np.isfinite(scale) or scale <= 0:
            return failed
        centre = box[:2] + box[2:] / 2.0 + displacement
        size = box[2:] * scale
        new_box = np.concatenate([centre - size / 2.0, size])
        return FlowResult(new_box, float(inliers.mean()), points, tracked, fb_error, inliers, displacement,
                          float(scale))

    @staticmethod
    def _median_scale(p: np.ndarray, q: np.ndarray) -> float:
        """Median over point pairs of ``‖q_i − q_j‖ / ‖p_i − p_j‖``; ``p``, ``q`` are ``[M, 2]``."""
        i, j = np.array(list(combinations(range(len(p)), 2))).T
        before = np.linalg.norm(p[i] - p[j], axis=1)
        after = np.linalg.norm(q[i] - q[j], axis=1)
        keep = before > 1e-6  # coincident grid points (a box below a pixel) carry no scale
        return float(np.median(after[keep] / before[keep])) if keep.any() else 1.0

    # ------------------------------------------------------ tracker protocol
    def init(self, frame: np.ndarray, box) -> None:
        """Remember ``frame`` (``[H, W, 3]`` uint8 BGR or grey) and ``box`` ``(x, y, w, h)``."""
        self._gray = to_gray(frame)
        self._box = validate_box(box, "init box")

    def update(self, frame: np.ndarray) -> tuple[np.ndarray, float]:
        """Track into ``frame``.

        Returns:
            ``([4] float64 (x, y, w, h), confidence)``; on a failed track the
            last box with confidence 0.

        Raises:
            RuntimeError: if called before :meth:`init`.
        """
        if self._gray is None or self._box is None:
            raise RuntimeError("call init(frame, box) before update(frame)")
        gray = to_gray(frame)
        result = self.track(self._gray, gray, self._box)
        self._gray = gray
        if result.ok:
            self._box = result.box
        return self._box.copy(), result.confidence
