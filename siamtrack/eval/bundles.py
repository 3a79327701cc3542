"""Exported bundles as evaluation trackers, with tracker hyper-parameters overridable at eval time.

A bundle's ``bundle.json`` carries the tracker hyper-parameters it was
exported with (``meta["tracker"]``: window influence, scale step, penalty,
learning rate ...). Sweeping them must not need a re-export, so
:class:`BundleTrackerFactory` reads and verifies the metadata once, merges the
overrides into ``meta["tracker"]`` and builds the tracker with
:class:`siamtrack.runtime.OrtBackend` + :func:`siamtrack.runtime.tracker_from_backend`
-- exactly what :func:`siamtrack.runtime.load_tracker` does, minus the
override. Only :mod:`siamtrack.runtime` is imported (numpy, cv2,
onnxruntime), never torch, and only when a bundle is actually used.
"""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any, Mapping, Sequence

__all__ = ["apply_tracker_overrides", "BundleTrackerFactory"]


def apply_tracker_overrides(meta: dict, overrides: Mapping[str, Any] | None,
                            allow_new_keys: bool = False, where: str = "bundle") -> dict:
    """A copy of ``meta`` whose ``meta["tracker"]`` is updated with ``overrides``.

    Args:
        meta: Verified bundle metadata (left untouched).
        overrides: Key → value; ``None`` values mean "keep the bundle's value"
            (so a config can list every sweepable key with ``null`` defaults).
        allow_new_keys: Accept keys the bundle's ``tracker`` block lacks (e.g.
            the optional ``subpixel`` of score-map trackers). Off by default, so
            a typo or a key of another tracker family fails loudly instead of
            being silently ignored.
        where: Name of the bundle for error messages.

    Returns:
        The updated copy.

    Raises:
        ValueError: naming an unknown key and the bundle's valid keys.
    """
    meta = copy.deepcopy(meta)
    tracker = meta.setdefault("tracker", {})
    updates = {k: v for k, v in (overrides or {}).items() if v is not None}
    unknown = sorted(set(updates) - set(tracker))
    if unknown and not allow_new_keys:
        raise ValueError(f"{where}: tracker option(s) {unknown} are not in this bundle's tracker block "
                         f"{sorted(tracker)} (head {meta.get('head', {}).get('type')!r}); fix the name, or set "
                         "tracker_allow_new=true for optional keys the tracker reads with a default")
    tracker.update(updates)
    return meta


class BundleTrackerFactory:
    """Callable that builds fresh trackers of one bundle (one per sequence).

    The metadata is verified (SHA-256 of the ONNX files) once, at construction;
    the onnxruntime sessions are created on the first call and shared by every
    tracker it builds: sessions are stateless, the tracking state lives in the
    tracker object, and sequences run one after another.

    Args:
        bundle_dir: Bundle folder.
        overrides: Tracker hyper-parameter overrides (see :func:`apply_tracker_overrides`).
        providers: onnxruntime execution providers (``None``: runtime default).
        threads: onnxruntime intra-op threads (``None``: runtime default).
        allow_new_keys: See :func:`apply_tracker_overrides`.

    Raises:
        siamtrack.runtime.BundleError: if the bundle fails verification.
        ValueError: for an unknown override key.
    """

    def __init__(self, bundle_dir: str | Path, overrides: Mapping[str, Any] | None = None,
                 providers: Sequence[str] | None = None, threads: int | None = None,
                 allow_new_keys: bool = False) -> None:
        from siamtrack.runtime import load_bundle_meta

        self.bundle_dir = Path(bundle_dir)
        self.providers = list(providers) if providers else None
        self.threads = threads
        base = load_bundle_meta(self.bundle_dir)
        self.meta = apply_tracker_overrides(base, overrides, allow_new_keys, where=str(self.bundle_dir))
        self.overrides = {k: v for k, v in (overrides or {}).items() if v is not None}
        self._backend = None

    def __call__(self):
        """A fresh tracker (``init`` / ``update``) on this bundle with the overridden parameters."""
        from siamtrack.runtime import OrtBackend, tracker_from_backend

        if self._backend is None:
            self._backend = OrtBackend(self.bundle_dir, self.meta, providers=self.providers, threads=self.threads)
        return tracker_from_backend(self._backend, self.meta)

    def info(self) -> dict:
        """Description for results.json: path, family, head, overrides and effective tracker parameters."""
        return {"kind": "bundle", "bundle": str(self.bundle_dir), "family": self.meta.get("family"),
                "head": self.meta.get("head", {}).get("type"), "tracker_overrides": dict(self.overrides),
                "tracker": dict(self.meta.get("tracker", {}))}
