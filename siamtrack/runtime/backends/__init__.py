"""Inference backends: the two exported graphs behind one small interface, found by name.

Trackers only ever talk to a :class:`Backend`, so the same tracking logic runs
on onnxruntime (``"onnxruntime"``, :mod:`siamtrack.runtime.backends.onnxruntime`)
or on the PyTorch model before export (``"torch"``, in ``siamtrack.export``,
which is what makes export parity testable end to end).

A backend is a factory ``(bundle_dir, meta, **options) -> Backend`` known by
name (:func:`create_backend`):

* a module ``siamtrack/runtime/backends/<name>.py`` that defines ``BACKEND``
  is found by its file name: adding a runtime backend is that one new file;
* a backend that lives elsewhere registers itself where it is defined
  (``@register_backend("<name>")``, e.g. in a plugin module named by an app's
  ``plugins=[...]``), or is listed in :data:`BACKENDS` as ``"module:attribute"``,
  imported the first time it is asked for. That is how the torch backend is
  known without the runtime ever importing torch.

A backend's options are its factory's keyword arguments after ``(bundle_dir,
meta)``: :func:`create_backend` refuses any other, naming the ones it takes.
The apps pick a backend with ``backend=<name>`` (``configs/backend/<name>.yaml``:
its name and options; :mod:`siamtrack.runtime.settings`).
"""

from __future__ import annotations

import importlib
import importlib.util
import inspect
import pkgutil
from pathlib import Path
from collections.abc import Mapping
from typing import Any, Callable, Protocol, runtime_checkable

import numpy as np

from siamtrack.runtime.bundle import BundleMeta

__all__ = ["BACKENDS", "Backend", "BackendFactory", "backend_names", "backend_options", "check_backend_options",
           "create_backend", "get_backend", "register_backend"]


@runtime_checkable
class Backend(Protocol):
    """What a tracker needs from a model: the template and search graphs."""

    def template(self, exemplar: np.ndarray) -> dict[str, np.ndarray]:
        """Run the template branch once per initialisation.

        Args:
            exemplar: ``[1, 3, Z, Z]`` float32, already normalised as the bundle's ``input`` says.

        Returns:
            The template graph's outputs by name, e.g. ``{"kernel": [1, C, k, k]}``.
        """
        ...

    def search(self, crops: np.ndarray, template_outputs: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """Run the search branch on a batch of search crops.

        Args:
            crops: ``[N, 3, S, S]`` float32 normalised search crops (N scales).
            template_outputs: What :meth:`template` returned.

        Returns:
            The search graph's outputs by name, e.g. ``{"response": [N, 1, R, R]}``.
        """
        ...


#: ``(bundle_dir, meta, **options) -> Backend``; ``bundle_dir`` may be ``None`` for backends that
#: read no bundle file (the torch backend on a model in memory).
BackendFactory = Callable[..., Backend]

#: Backends outside this package, by name: a factory or ``"module:attribute"`` imported on first use.
BACKENDS: dict[str, BackendFactory | str] = {"torch": "siamtrack.export.torch_backend:TorchBackend"}


def register_backend(name: str, factory: BackendFactory | str | None = None) -> Any:
    """Make ``name`` usable as ``load_tracker(..., backend=name)`` and as the apps' ``backend=<name>``.

    A module-level call, or a decorator on the factory (``@register_backend("tensorrt")``)
    in the file that defines it.

    Args:
        name: Backend name.
        factory: ``(bundle_dir, meta, **options) -> Backend``, or ``"module:attribute"``
            naming one (imported only when the backend is used); ``None``: return a decorator.

    Returns:
        ``None``, or (without ``factory``) the decorator, which returns the factory unchanged.
    """
    if factory is None:
        def decorate(fn: BackendFactory) -> BackendFactory:
            BACKENDS[name] = fn
            return fn

        return decorate
    BACKENDS[name] = factory
    return None


def _package_modules() -> list[str]:
    return sorted(m.name for m in pkgutil.iter_modules([str(Path(__file__).parent)]) if not m.name.startswith("_"))


def backend_names() -> list[str]:
    """Every backend name known, without importing any backend."""
    return sorted(set(BACKENDS) | set(_package_modules()))


def get_backend(name: str) -> BackendFactory:
    """The factory of backend ``name`` (imported now if it was given as ``"module:attribute"``).

    Raises:
        ValueError: for an unknown name, listing the known ones, or one whose module cannot be imported.
    """
    entry = BACKENDS.get(name)
    if entry is None and name in _package_modules():
        entry = f"{__name__}.{name}:BACKEND"
    if entry is None:
        raise ValueError(f"unknown backend {name!r}; known backends: {backend_names()} (a new one is a module "
                         "siamtrack/runtime/backends/<name>.py defining BACKEND, or @register_backend(name) in a "
                         "module the app's plugins=[...] names)")
    if isinstance(entry, str):
        module, _, attribute = entry.partition(":")
        try:
            entry = getattr(importlib.import_module(module), attribute)
        except ImportError as exc:  # e.g. the torch backend in the torch-free install
            raise ValueError(f"backend {name!r} cannot be loaded: {exc}; install what it needs (the torch "
                             "backend: pip install 'siamtrack[train]')") from exc
        BACKENDS[name] = entry
    return entry


def backend_options(name: str) -> tuple[str, ...] | None:
    """The options backend ``name`` takes: its factory's keyword arguments after ``(bundle_dir, meta)``.

    Returns:
        Their names, or ``None`` when the factory takes ``**options`` (anything) or has no signature.

    Raises:
        ValueError: for an unknown backend name.
    """
    factory = get_backend(name)
    try:
        parameters = list(inspect.signature(factory).parameters.values())[2:]
    except (TypeError, ValueError):  # a builtin without a signature
        return None
    if any(p.kind is inspect.Parameter.VAR_KEYWORD for p in parameters):
        return None
    return tuple(p.name for p in parameters if p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY))


def create_backend(name: str, bundle_dir: str | Path | None, meta: BundleMeta, **options: Any) -> Backend:
    """Build backend ``name`` for a verified bundle.

    Args:
        name: ``"onnxruntime"``, ``"torch"`` or any registered name (:func:`backend_names`).
        bundle_dir: The bundle folder (``None`` where the backend reads no file).
        meta: The bundle's verified metadata.
        **options: The backend's own settings (onnxruntime: ``providers``, ``threads``;
            torch: ``model`` or ``checkpoint``).

    Raises:
        ValueError: for an unknown backend name (listing the known ones), or an option the backend
            does not take (listing the ones it does).
    """
    check_backend_options(name, options)
    return get_backend(name)(bundle_dir, meta, **options)


def check_backend_options(name: str, options: Mapping[str, Any]) -> None:
    """Refuse an option backend ``name`` does not take (:func:`backend_options`), before anything is built.

    Raises:
        ValueError: for an unknown backend, or naming the options it does not take and those it does.
    """
    known = backend_options(name)
    unknown = sorted(set(options) - set(known)) if known is not None else []
    if unknown:
        raise ValueError(f"backend {name!r} takes no option(s) {unknown}; its options: {list(known)}")
