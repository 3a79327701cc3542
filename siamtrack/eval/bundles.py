"""Exported bundles as evaluation trackers, with tracker hyper-parameters overridable at eval time.

A bundle's ``bundle.json`` carries the tracker hyper-parameters it was
exported with (its ``tracker`` block: window influence, scale step, penalty,
learning rate ...). Sweeping them must not need a re-export, so
:class:`BundleTrackerFactory` reads and verifies the metadata once, merges the
overrides into the ``tracker`` block (validated again, as at load) and builds
trackers on the backend the app names with
:func:`siamtrack.runtime.settings.bundle_tracker_factory` -- the helper every
app builds its trackers with, plus the override. Only :mod:`siamtrack.runtime`
is imported (numpy, cv2, onnxruntime), never torch (unless the ``torch``
backend is asked for), and only when a bundle is actually used.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any, Mapping, Sequence

if TYPE_CHECKING:
    from siamtrack.runtime import BundleMeta

__all__ = ["apply_tracker_overrides", "BundleTrackerFactory"]


def apply_tracker_overrides(meta: BundleMeta, overrides: Mapping[str, Any] | None,
                            allow_new_keys: bool = False, where: str = "bundle") -> BundleMeta:
    """``meta`` with its ``tracker`` block updated with ``overrides``, validated as at load.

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
        The updated :class:`~siamtrack.runtime.BundleMeta`.

    Raises:
        ValueError: naming an unknown key and the bundle's valid keys.
        siamtrack.runtime.BundleError: for a value the tracker refuses (the key is named).
    """
    from siamtrack.runtime import BundleMeta

    updates = {k: v for k, v in (overrides or {}).items() if v is not None}
    unknown = sorted(set(updates) - set(meta.tracker))
    if unknown and not allow_new_keys:
        raise ValueError(f"{where}: tracker option(s) {unknown} are not in this bundle's tracker block "
                         f"{sorted(meta.tracker)} (head {meta.head.type!r}); fix the name, or set "
                         "tracker_allow_new=true for optional keys the tracker reads with a default")
    if not updates:
        return meta
    return BundleMeta.from_dict({**meta.to_dict(), "tracker": {**meta.tracker, **updates}},
                                where=f"{where} (tracker overrides {updates})")


class BundleTrackerFactory:
    """Callable that builds fresh trackers of one bundle (one per sequence).

    The metadata is verified (SHA-256 of the ONNX files) and the backend's name
    and options checked once, at construction; the backend (onnxruntime: its
    sessions) is created on the first call and shared by every tracker it
    builds: sessions are stateless, the tracking state lives in the tracker
    object, and sequences run one after another.

    Args:
        bundle_dir: Bundle folder.
        overrides: Tracker hyper-parameter overrides (see :func:`apply_tracker_overrides`).
        providers: onnxruntime execution providers (``None``: runtime default).
        threads: onnxruntime intra-op threads (``None``: runtime default).
        allow_new_keys: See :func:`apply_tracker_overrides`.
        backend: The backend: a name or ``{name: ..., <option>: ...}``
            (:func:`~siamtrack.runtime.settings.backend_settings`; default onnxruntime).

    Raises:
        siamtrack.runtime.BundleError: if the bundle fails verification or an override value is
            refused (the key is named).
        ValueError: for an unknown override key, or an unknown backend (listing the known ones).
    """

    def __init__(self, bundle_dir: str | Path, overrides: Mapping[str, Any] | None = None,
                 providers: Sequence[str] | None = None, threads: int | None = None,
                 allow_new_keys: bool = False, backend: Any = "onnxruntime") -> None:
        from siamtrack.runtime import load_bundle_meta
        from siamtrack.runtime.settings import backend_settings

        self.bundle_dir = Path(bundle_dir)
        self.providers = list(providers) if providers else None
        self.threads = threads
        self.backend, _ = backend_settings(backend, threads=threads, providers=self.providers)  # checked now
        self._backend = backend
        base = load_bundle_meta(self.bundle_dir)
        self.meta = apply_tracker_overrides(base, overrides, allow_new_keys, where=str(self.bundle_dir))
        self.overrides = {k: v for k, v in (overrides or {}).items() if v is not None}
        self._make = None

    def __call__(self):
        """A fresh tracker (``init`` / ``update``) on this bundle with the overridden parameters."""
        from siamtrack.runtime.settings import bundle_tracker_factory

        if self._make is None:
            self._make = bundle_tracker_factory(self.bundle_dir, self._backend, threads=self.threads,
                                                providers=self.providers, meta=self.meta)
        return self._make()

    def info(self) -> dict:
        """Description for results.json: path, family, head, backend, overrides and effective tracker parameters."""
        return {"kind": "bundle", "bundle": str(self.bundle_dir), "family": self.meta.family,
                "head": self.meta.head.type, "backend": self.backend, "tracker_overrides": dict(self.overrides),
                "tracker": dict(self.meta.tracker)}
