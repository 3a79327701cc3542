"""Plugins: the user's own modules, named on the command line, imported before anything is built.

Every app takes ``plugins=[mypkg, ...]`` (``configs/*.yaml``: ``plugins: []``)::

    siamtrack-train plugins=[mypkg] hydra.searchpath=[file:///path/to/mypkg/conf] model=tiny3

:func:`load_plugins` imports each named module before the config is checked or
anything is built; a package is imported with all its submodules (but
``__main__``), so whatever they register on import is known wherever in the
package it lives: a ``Backbone`` subclass or an ``@register_part`` network part
(:mod:`siamtrack.models.registry`), a dataset reader (``@register_reader``), a
runtime backend (``@register_backend``), an evaluation baseline
(``@register_baseline``), an export signature. Name a module
(``plugins=[mypkg.tracking]``) to import only that one.

What that trusts, and what it does not:

* the ``_target_`` of a loaded plugin is looked up and key-checked like
  siamtrack's own (:func:`is_trusted_target`); both are the user's code choice;
* nothing is ever imported because a checkpoint or ``bundle.json`` names it: a
  checkpoint records the plugins its network needs (:func:`plugins_of_modules`,
  written by the trainer) and loading it refuses, naming them, unless the
  command line named them too (:func:`check_required_plugins`);
* a bundle needs no plugin at all (ONNX + ``bundle.json``), unless the user asks
  for a plugin's runtime backend by name.

Torch-free: the runtime apps (``siamtrack-track``, ``-trax``, ``-eval``) take plugins too.
"""

from __future__ import annotations

import importlib
import pkgutil
import re
from collections.abc import Iterable
from typing import Any

__all__ = ["PluginError", "check_plugin_names", "check_required_plugins", "is_trusted_target", "load_plugins",
           "loaded_plugins", "plugin_for", "plugins_of_modules"]

_MODULE_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z_][A-Za-z0-9_]*)*$")
_OWN = "siamtrack"

#: The plugins imported in this process through :func:`load_plugins`, in order (a set with an order).
_LOADED: dict[str, None] = {}


class PluginError(ValueError):
    """A plugin cannot be imported, or something read from a file needs a plugin the command line did not name."""


def _is_under(module: str, package: str) -> bool:
    return module == package or module.startswith(package + ".")


def check_plugin_names(names: Any, where: str = "plugins") -> list[str]:
    """``names`` as a list of dotted module names (``None``: none; one string: one), else :class:`PluginError`.

    Args:
        names: ``plugins=`` as given (a list, a ``ListConfig``, one string or ``None``), or the ``plugins``
            entry of a checkpoint (untrusted data: only checked, never imported here).
        where: The setting or file, for the message.
    """
    if names is None:
        return []
    if isinstance(names, str):
        names = [names]
    try:
        names = list(names)
    except TypeError:
        raise PluginError(f"{where}={names!r} must be a list of module names, e.g. plugins=[mypkg]") from None
    bad = [n for n in names if not isinstance(n, str) or not _MODULE_NAME.match(n)]
    if bad:
        raise PluginError(f"{where}: {bad[0]!r} is not a module name (dotted Python identifiers, e.g. "
                          "plugins=[mypkg,otherpkg.parts])")
    return list(dict.fromkeys(names))


def _import(name: str, plugin: str) -> Any:
    try:
        return importlib.import_module(name)
    except Exception as exc:  # an import runs the module's code: any error can come out of it
        what = f"its module {name}" if name != plugin else name
        raise PluginError(f"plugins=[{plugin}]: importing {what} failed ({type(exc).__name__}: {exc}); put the "
                          f"folder holding {plugin.split('.')[0]} on PYTHONPATH (or pip install it), or name "
                          "only the modules to load") from exc


def load_plugins(names: Any, where: str = "plugins") -> list[str]:
    """Import the plugin modules ``names`` (and every submodule of a package), once per process.

    Args:
        names: Module names (see :func:`check_plugin_names`); siamtrack's own are skipped (always known).
        where: The setting, for messages.

    Returns:
        The names, checked.

    Raises:
        PluginError: for a bad name or a module that fails to import (naming it and what to do).
    """
    names = check_plugin_names(names, where)
    for name in names:
        if name in _LOADED or _is_under(name, _OWN):
            continue
        module = _import(name, name)
        if hasattr(module, "__path__"):  # a package: its parts register wherever in it they are defined
            for info in pkgutil.walk_packages(module.__path__, prefix=f"{name}.", onerror=lambda sub: None):
                if info.name.rsplit(".", 1)[-1] != "__main__":  # running it would start the package's own app
                    _import(info.name, name)
        _LOADED[name] = None
    return names


def loaded_plugins() -> tuple[str, ...]:
    """The plugins :func:`load_plugins` imported in this process, in order."""
    return tuple(_LOADED)


def plugin_for(module: str) -> str | None:
    """The loaded plugin that ``module`` belongs to (the longest one it equals or lies under), or ``None``."""
    owners = [p for p in _LOADED if _is_under(module, p)]
    return max(owners, key=len) if owners else None


def is_trusted_target(target: str) -> bool:
    """Whether a ``_target_`` names something of siamtrack or of a loaded plugin (then it is looked up and checked)."""
    return _is_under(target, _OWN) or plugin_for(target.rpartition(".")[0] or target) is not None


def plugins_of_modules(modules: Iterable[str]) -> list[str]:
    """The plugins a checkpoint must record for parts defined in ``modules``: siamtrack's need none.

    Each module outside siamtrack maps to the loaded plugin it belongs to, or to itself when it was
    imported some other way (then a later load must name that module).
    """
    out = [plugin_for(m) or m for m in modules if not _is_under(m, _OWN)]
    return list(dict.fromkeys(out))


def check_required_plugins(required: Any, where: str) -> list[str]:
    """Refuse, naming them, the recorded plugins that this process has not loaded from the command line.

    Args:
        required: The ``plugins`` entry of a checkpoint (plain data, never imported here).
        where: The file, for the message, e.g. ``"checkpoint runs/a/step_4.pt"``.

    Returns:
        The required names (all loaded).

    Raises:
        PluginError: naming the plugins to add to ``plugins=[...]``, or a malformed entry.
    """
    names = check_plugin_names(required, f"{where}: its plugins entry")
    missing = [n for n in names if plugin_for(n) is None]
    if missing:
        raise PluginError(f"{where} needs plugin(s) {', '.join(missing)} (its network is built from their parts); "
                          f"name them on the command line: plugins=[{','.join(missing)}] (siamtrack never imports "
                          "a module because a file names it)")
    return names
