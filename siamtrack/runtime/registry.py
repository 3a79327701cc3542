"""Which tracker class serves which ``head.type``, and the tracker interface."""

from __future__ import annotations

from typing import Callable, Protocol, runtime_checkable

import numpy as np

from siamtrack.runtime.backend import Backend
from siamtrack.runtime.bundle import BundleError, require
from siamtrack.runtime.siamfc import ScoreMapTracker
from siamtrack.runtime.siamrpn import SiamRPNTracker

__all__ = ["Tracker", "TRACKERS", "register_tracker", "tracker_from_backend"]


@runtime_checkable
class Tracker(Protocol):
    """An online single-object tracker."""

    def init(self, frame: np.ndarray, box) -> None:
        """Start on ``frame`` (``[H, W, 3]`` uint8 BGR) with ``box`` ``(x, y, w, h)``."""
        ...

    def update(self, frame: np.ndarray) -> tuple[np.ndarray, float]:
        """Return ``([4] float64 (x, y, w, h), score)`` for the next frame."""
        ...


#: ``head.type`` → tracker factory ``(backend, meta) -> Tracker``.
TRACKERS: dict[str, Callable[[Backend, dict], Tracker]] = {"score_map": ScoreMapTracker, "rpn": SiamRPNTracker}


def register_tracker(head_type: str, factory: Callable[[Backend, dict], Tracker]) -> None:
    """Make bundles with ``head.type == head_type`` use ``factory`` (e.g. SiamRPN's tracker)."""
    TRACKERS[head_type] = factory


def tracker_from_backend(backend: Backend, meta: dict) -> Tracker:
    """Build the tracker that ``meta["head"]["type"]`` asks for, on any backend.

    Args:
        backend: :class:`~siamtrack.runtime.backend.OrtBackend` or the torch adapter.
        meta: Bundle metadata.

    Raises:
        BundleError: for a head type with no registered tracker.
    """
    head_type = require(meta, "head.type")
    if head_type not in TRACKERS:
        raise BundleError(f"no tracker for head.type {head_type!r}; this runtime knows "
                          f"{sorted(TRACKERS)}")
    return TRACKERS[head_type](backend, meta)
