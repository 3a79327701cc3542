"""The apps' backend settings → trackers of a bundle: the one helper ``siamtrack-track``, ``-eval``, ``-trax``
and ``siamtrack-bench runtime`` build their trackers with.

An app names its backend with ``backend=<name>``: in ``siamtrack-track``,
``-eval`` and ``-trax`` that picks ``configs/backend/<name>.yaml`` (its ``name``
and options, each overridable: ``backend.checkpoint=...``; a plugin adds its own
YAML through ``hydra.searchpath``), in ``siamtrack-bench runtime`` it is a name
with ``backend_options={...}``. The apps' ``threads=`` and ``providers=`` are
shorthands for the options of the same name, passed only when set. The backend
refuses options it does not take (:func:`~siamtrack.runtime.backends.create_backend`),
and an unknown name lists the known ones.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, Callable

from siamtrack.runtime.backends import backend_names, check_backend_options
from siamtrack.runtime.bundle import BundleMeta
from siamtrack.runtime.registry import Tracker, tracker_factory

__all__ = ["DEFAULT_BACKEND", "app_backend", "backend_settings", "bundle_tracker_factory"]

#: The backend of every app unless ``backend=`` says otherwise.
DEFAULT_BACKEND = "onnxruntime"


def _plain(node: Any) -> Any:
    """An app's config node as plain data (nested lists and dicts too); anything else as it is."""
    from omegaconf import DictConfig, OmegaConf  # a core dependency: the apps are Hydra apps

    return OmegaConf.to_container(node, resolve=True) if isinstance(node, DictConfig) else node


def app_backend(cfg: Mapping[str, Any]) -> dict[str, Any]:
    """The backend settings of an app's config (``backend``, ``threads``, ``providers``) as keyword arguments of
    :func:`bundle_tracker_factory`."""
    providers = cfg.get("providers")
    return {"backend": cfg.get("backend") or DEFAULT_BACKEND, "threads": cfg.get("threads"),
            "providers": list(providers) if providers else None}


def backend_settings(backend: Any = DEFAULT_BACKEND, options: Mapping[str, Any] | None = None,
                     threads: int | None = None, providers: Sequence[str] | None = None,
                     where: str = "backend") -> tuple[str, dict[str, Any]]:
    """``(backend name, its options)`` from an app's settings.

    Args:
        backend: A name, or a mapping ``{name: <name>, <option>: <value>, ...}`` (``configs/backend/*.yaml``).
        options: More options (``siamtrack-bench runtime backend_options={...}``).
        threads: The app's ``threads=`` (``None``: not passed).
        providers: The app's ``providers=`` (``None``: not passed).
        where: The setting, for messages.

    Raises:
        ValueError: for a backend without a name, a name no backend has (listing the known ones) or an
            option it does not take (listing those it does), checked before any session is built.
    """
    extra = dict(_plain(options) or {})
    backend = _plain(backend)
    if isinstance(backend, Mapping):
        values = dict(backend)
        name = values.pop("name", None)
        extra = {**values, **extra}
    else:
        name = backend
    if not isinstance(name, str) or not name:
        raise ValueError(f"{where} names no backend ({backend!r}); give backend=<name>, one of {backend_names()}")
    if threads is not None:
        extra["threads"] = threads
    if providers:
        extra["providers"] = list(providers)
    check_backend_options(name, extra)  # an unknown name or option fails here, before any session is built
    return name, extra


def bundle_tracker_factory(bundle_dir: str | Path, backend: Any = DEFAULT_BACKEND,
                           options: Mapping[str, Any] | None = None, *, threads: int | None = None,
                           providers: Sequence[str] | None = None,
                           meta: BundleMeta | None = None) -> Callable[[], Tracker]:
    """Verify a bundle, build the backend the app's settings name (once), and return a maker of fresh trackers.

    Args:
        bundle_dir: The bundle folder.
        backend, options, threads, providers: As :func:`backend_settings`.
        meta: The bundle's metadata when the caller verified it already (e.g. with tracker overrides).

    Returns:
        ``() -> Tracker``: one tracker per call, all on the one backend (its sessions are stateless).

    Raises:
        BundleError: if the bundle fails verification or its head type has no tracker.
        ValueError: for an unknown backend, or an option it does not take.
    """
    name, kwargs = backend_settings(backend, options, threads, providers)
    return tracker_factory(bundle_dir, name, meta=meta, **kwargs)
