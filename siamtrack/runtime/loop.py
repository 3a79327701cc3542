"""The one tracking loop: initialise on the first frame, update on every later one, record and time it.

Every place that runs a tracker over frames goes through :func:`run_tracker`:
``siamtrack-track`` (one target, and several through a controller adapter),
one-pass evaluation (:func:`siamtrack.eval.runner.run_sequence`), the VOT
supervised protocol (:func:`siamtrack.eval.vot.run_vot_sequence`: one call per
(re)initialisation, stopped by its callback at a failure) and the runtime
benchmark (:func:`siamtrack.bench.runtime.frame_latencies`).

Per frame ``i`` of ``frames`` (an iterable, read lazily: a frame is decoded
only when the loop gets to it):

1. frame 0: ``tracker.init(frame, init_box)``; its box is ``init_box`` and its
   score NaN (nothing was searched); later frames: ``box, score =
   tracker.update(frame)``;
2. only the ``init``/``update`` call is timed (reading frames, callbacks and
   bookkeeping are not the tracker's cost);
3. the box is checked to have the initial box's shape and recorded;
4. ``on_frame(index, frame, box, score)`` runs; a true return value ends the
   run after this frame (the VOT protocol stops at a failure this way).

When a frame after the first fails -- a tracker or reader error, a bad box,
a callback error, Ctrl-C -- :class:`TrackingAborted` carries the
:class:`TrackRun` of the frames before it (``partial_on_error=False``
re-raises the error itself: evaluation fails on a broken tracker). A failure
on the first frame is raised as it is: nothing was tracked.

A "tracker" is anything with ``init(frame, init_box)`` and ``update(frame) ->
(box, score)``; ``box`` may be ``[4]`` ``(x, y, w, h)`` or, for a tracker of
``K`` targets at once, ``[K, 4]`` with ``[K]`` scores. Numpy only.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any, Callable, Iterable, Protocol

import numpy as np

__all__ = ["FrameCallback", "LoopTracker", "TrackRun", "TrackingAborted", "run_tracker"]


class LoopTracker(Protocol):
    """What :func:`run_tracker` needs: ``init`` once, ``update`` per later frame."""

    def init(self, frame: np.ndarray, box) -> Any:
        """Start on ``frame`` with the initial box (``[4]``, or ``[K, 4]`` for ``K`` targets)."""

    def update(self, frame: np.ndarray) -> tuple[Any, Any]:
        """``(box, score)`` in ``frame``, shaped as the initial box and its leading axes."""


#: ``on_frame(index, frame, box, score) -> stop``: after frame ``index`` was recorded; a true return
#: ends the run. ``box`` is the recorded float64 array (``init_box`` on the first frame, score NaN).
FrameCallback = Callable[[int, np.ndarray, np.ndarray, Any], Any]


@dataclass
class TrackRun:
    """What :func:`run_tracker` recorded.

    Attributes:
        boxes: ``[T, 4]`` float64 ``(x, y, w, h)`` (``[T, K, 4]`` for ``K`` targets); row 0 is the initial box.
        scores: ``[T]`` float64 (``[T, K]``); NaN on frame 0.
        frame_seconds: ``[T]`` seconds spent in ``init`` (row 0) and ``update`` per frame.
    """

    boxes: np.ndarray
    scores: np.ndarray
    frame_seconds: np.ndarray

    @property
    def seconds(self) -> float:
        """Tracking time: ``init`` and every ``update``."""
        return float(self.frame_seconds.sum())

    @property
    def fps(self) -> float:
        """Frames per second of tracking time (all frames, init included)."""
        seconds = self.seconds
        return len(self.boxes) / seconds if seconds > 0 else float("inf")


class TrackingAborted(RuntimeError):
    """Tracking stopped at frame ``index``; ``partial`` holds the results of the frames before it.

    Attributes:
        index: The frame that failed (its index as :func:`run_tracker` counts, from ``start``).
        partial: The results of the frames before it: a :class:`TrackRun` (callers that
            record more per frame, such as ``siamtrack-track`` with several targets,
            re-raise with their own result type).
        cause: The original exception.
    """

    def __init__(self, index: int, partial, cause: BaseException) -> None:
        text = str(cause) if str(cause).startswith(f"frame {index}:") else f"frame {index}: {cause}"
        super().__init__(f"tracking stopped at {text}")
        self.index, self.partial, self.cause = index, partial, cause


def _recorded_box(box, expected: np.ndarray, index: int, where: str) -> np.ndarray:
    """``box`` as a new float64 array shaped like ``expected`` (any array of as many numbers is accepted)."""
    box = np.array(box, dtype=np.float64)
    if box.size != expected.size:
        raise ValueError(f"{where}frame {index}: tracker returned a box of shape {box.shape}, "
                         f"expected {expected.shape}")
    return box.reshape(expected.shape)


def run_tracker(tracker: LoopTracker, frames: Iterable[np.ndarray], init_box, on_frame: FrameCallback | None = None,
                *, start: int = 0, where: str = "", partial_on_error: bool = True) -> TrackRun:
    """Run ``tracker`` over ``frames``, initialised with ``init_box`` on the first one (module docstring).

    Args:
        tracker: Anything with ``init(frame, box)`` and ``update(frame) -> (box, score)``.
        frames: Iterable of ``[H, W, 3]`` uint8 BGR frames; the first one initialises.
        init_box: ``(x, y, w, h)`` (or ``[K, 4]`` for a tracker of several targets);
            ``init`` gets a float64 copy.
        on_frame: Optional ``callback(index, frame, box, score)`` after each frame; return
            ``True`` to stop after it.
        start: Index of the first frame, for callbacks and messages (a VOT
            re-initialisation runs from the middle of a sequence).
        where: Prefix of error messages, e.g. ``"sequence 'car' "``.
        partial_on_error: Wrap a failure after the first frame in :class:`TrackingAborted`
            (with the partial results); ``False`` re-raises the failure unchanged.

    Returns:
        :class:`TrackRun` of the frames tracked (all of them unless ``on_frame`` stopped the run).

    Raises:
        ValueError: if ``frames`` is empty, or (wrapped as below) a returned box
            has another number of values than ``init_box``.
        TrackingAborted: when a frame after the first fails, or is interrupted; it
            carries the frames tracked before (see ``partial_on_error``).
    """
    first = np.array(init_box, dtype=np.float64)
    no_score = np.full(first.shape[:-1], np.nan)
    boxes: list[np.ndarray] = []
    scores: list[Any] = []
    seconds: list[float] = []

    def record() -> TrackRun:
        return TrackRun(np.stack(boxes), np.asarray(scores, dtype=np.float64), np.asarray(seconds))

    try:
        for offset, frame in enumerate(frames):
            index = start + offset
            began = time.perf_counter()
            if offset == 0:
                tracker.init(frame, first.copy())
                box, score = first, no_score
            else:
                box, score = tracker.update(frame)
            seconds.append(time.perf_counter() - began)
            box = _recorded_box(box, first, index, where)
            score = float(score) if no_score.ndim == 0 else np.asarray(score, dtype=np.float64).reshape(no_score.shape)
            boxes.append(box)
            scores.append(score)
            if on_frame is not None and on_frame(index, frame, box, score):
                break
    except (Exception, KeyboardInterrupt) as exc:
        del seconds[len(boxes):]  # a frame whose box was refused is not part of the result
        if not boxes or not partial_on_error:
            raise
        raise TrackingAborted(start + len(boxes), record(), exc) from exc
    if not boxes:
        raise ValueError("no frames to track")
    return record()
