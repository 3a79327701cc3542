"""Which tracker class serves which ``head.type``, the tracker interface, and trackers for a bundle folder."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Callable, Mapping, Protocol, runtime_checkable

import numpy as np

from siamtrack.runtime.backends import Backend, create_backend
from siamtrack.runtime.bundle import BundleError, BundleMeta, load_bundle_meta, register_head, require
from siamtrack.runtime.siamfc import ScoreMapParams, ScoreMapTracker
from siamtrack.runtime.siamrpn import RPNParams, SiamRPNTracker

__all__ = ["Tracker", "TRACKERS", "load_tracker", "register_tracker", "tracker_factory", "tracker_from_backend",
           "tracker_keys"]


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
TRACKERS: dict[str, Callable[[Backend, BundleMeta], Tracker]] = {}


def register_tracker(head_type: str, factory: Callable[[Backend, BundleMeta], Tracker],
                     params: Callable[[Mapping[str, Any], str], Any] | None = None) -> None:
    """Make bundles with ``head.type == head_type`` use ``factory`` (e.g. SiamRPN's tracker).

    Args:
        head_type: The ``head.type`` value.
        factory: ``(backend, meta) -> Tracker``.
        params: Optional ``parse(bundle.json dict, where) -> parameters``: run once by
            :meth:`BundleMeta.from_dict <siamtrack.runtime.bundle.BundleMeta.from_dict>`
            (so a bad value fails at load, naming the key) and kept as ``meta.params``.
    """
    TRACKERS[head_type] = factory
    if params is not None:
        register_head(head_type, params)


register_tracker("score_map", ScoreMapTracker, ScoreMapParams.from_meta)
register_tracker("rpn", SiamRPNTracker, RPNParams.from_meta)


def tracker_keys(head_type: str) -> tuple[str, ...] | None:
    """The ``tracker`` keys the tracker of ``head_type`` reads (its ``params_type.TRACKER_KEYS``).

    Returns:
        The keys, or ``None`` for a head type with no registered tracker or one that does not list them.
    """
    params_type = getattr(TRACKERS.get(head_type), "params_type", None)
    keys = getattr(params_type, "TRACKER_KEYS", None)
    return tuple(keys) if keys is not None else None


def tracker_from_backend(backend: Backend, meta: BundleMeta | Mapping[str, Any]) -> Tracker:
    """Build the tracker that the bundle's ``head.type`` asks for, on any backend.

    Args:
        backend: An onnxruntime or torch backend (:func:`~siamtrack.runtime.backends.create_backend`)
            or any object with the :class:`~siamtrack.runtime.backends.Backend` interface.
        meta: The bundle's :class:`~siamtrack.runtime.bundle.BundleMeta` (or, for tests and
            adapters, the blocks the tracker reads, as a mapping).

    Raises:
        BundleError: for a head type with no registered tracker.
    """
    return _factory_for(meta)(backend, meta)


def _factory_for(meta: BundleMeta | Mapping[str, Any]) -> Callable[[Backend, BundleMeta], Tracker]:
    head_type = meta.head.type if isinstance(meta, BundleMeta) else require(meta, "head.type")
    if head_type not in TRACKERS:
        raise BundleError(f"no tracker for head.type {head_type!r}; this runtime knows "
                          f"{sorted(TRACKERS)}")
    return TRACKERS[head_type]


def tracker_factory(bundle_dir: str | Path, backend: str = "onnxruntime", meta: BundleMeta | None = None,
                    **options: Any) -> Callable[[], Tracker]:
    """Verify a bundle and build one backend for it; return a maker of fresh trackers on that backend.

    The backend (for onnxruntime: its two sessions) is created once, here, and
    shared by every tracker made: sessions are stateless, the tracking state
    lives in the tracker.

    Args:
        bundle_dir: Folder with ``bundle.json`` and the graph files.
        backend: Backend name (:func:`~siamtrack.runtime.backends.backend_names`).
        meta: The bundle's metadata when the caller already verified it (e.g. with
            tracker overrides applied); ``None`` reads and verifies ``bundle_dir``.
        **options: Backend settings (onnxruntime: ``providers``, ``threads``; torch:
            ``model`` or ``checkpoint``).

    Returns:
        ``() -> Tracker``.

    Raises:
        BundleError: if the bundle fails verification or its head type is unknown.
        ValueError: for an unknown backend.
    """
    meta = load_bundle_meta(bundle_dir) if meta is None else meta
    make = _factory_for(meta)  # an unknown head type fails before any session is built
    shared = create_backend(backend, bundle_dir, meta, **options)
    return lambda: make(shared, meta)


def load_tracker(bundle_dir: str | Path, backend: str = "onnxruntime", **options: Any) -> Tracker:
    """Verify a bundle and build its tracker on a backend (onnxruntime unless told otherwise).

    Args:
        bundle_dir: Folder with ``bundle.json`` and the ONNX files.
        backend: ``"onnxruntime"`` (default), ``"torch"`` (needs ``model=`` or
            ``checkpoint=``, and torch installed) or another registered backend.
        **options: Backend settings: onnxruntime ``providers`` (default CPU) and
            ``threads`` (``intra_op_num_threads``; ``None``: onnxruntime's default).

    Returns:
        A tracker with ``init(frame, box)`` and ``update(frame) -> (box, score)``.

    Raises:
        BundleError: if the bundle fails verification or its head type is unknown.
        ValueError: for an unknown backend (named, with the known ones).
    """
    return tracker_factory(bundle_dir, backend, **options)()
