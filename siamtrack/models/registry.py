"""Build a network from a stored ``_target_`` tree through registered parts only, never by import.

A checkpoint holds the run's resolved config, including ``model.net``: the
``_target_`` tree ``configs/model/*.yaml`` assembled the network from. Handing
that tree to Hydra's ``instantiate`` would let whoever wrote the file name any
callable (``builtins.open`` truncates a file, ``torch.load`` with
``weights_only: false`` runs pickled code), and a prefix check is no defence:
``siamtrack.models.siamfc.torch.load`` resolves to ``torch.load`` through a
module attribute. So loaded trees are rebuilt here instead:

* ``_target_`` must be the exact dotted name of a registered part
  (:data:`NETWORK_PARTS`): the stored string is only a key, never imported or
  walked. A part registers itself where it is defined: every
  :class:`~siamtrack.models.backbones.base.Backbone` subclass by being one, any
  other part with :func:`register_part` (decorator or module-level call) under its
  own ``<module>.<qualified name>``. siamtrack's parts are those of the
  :data:`MODELS_PACKAGE` modules, all imported on the first lookup (a fixed list:
  this package's files); a plugin's once the command line names it
  (``plugins=[mypkg]``, :mod:`siamtrack.plugins`): a checkpoint records which plugins
  its network needs (:func:`part_modules`), and loading it refuses unless they were named;
* ``_partial_: true`` makes a factory (``functools.partial``), as in Hydra;
* every other key of the ``_name_`` form (``_args_``, ``_recursive_``,
  ``_convert_``, ...) is refused, and so is any value that is not plain JSON-like
  data (``None``, bool, int, float, str, lists and string-keyed dicts);
* the whole tree is checked before the first call, so a refused tree builds
  nothing at all;
* a backbone's ``pretrained`` source is not loaded again (``pretrained`` is
  passed as ``None``): the checkpoint's own weights replace the network's, and a
  stored tree must not make siamtrack read a file it names.

The user's own composed config (``siamtrack-train``) still goes through Hydra:
that is the user's code choice, not data read from a file.
"""

from __future__ import annotations

import functools
import importlib
import pkgutil
import re
from collections.abc import Iterator, Mapping
from typing import Any, Callable, TypeVar

from torch import nn

__all__ = ["MODELS_PACKAGE", "NETWORK_PARTS", "UnsafeConfigError", "build_network", "check_network_tree",
           "network_part", "part_modules", "part_name", "register_part"]

#: The package whose modules hold siamtrack's own network parts (imported on the first lookup).
MODELS_PACKAGE = "siamtrack.models"

T = TypeVar("T")


def part_name(part: Callable[..., Any]) -> str:
    """The name a config's ``_target_`` gives ``part``: ``<module>.<qualified name>``."""
    return f"{part.__module__}.{part.__qualname__}"


class _Parts(Mapping):
    """Name → registered part; the first lookup imports every module of :data:`MODELS_PACKAGE`."""

    def __init__(self) -> None:
        self._parts: dict[str, Callable[..., Any]] = {}
        self._discovered = False

    def _all(self) -> dict[str, Callable[..., Any]]:
        if not self._discovered:
            self._discovered = True  # before importing: the modules register while they load
            package = importlib.import_module(MODELS_PACKAGE)
            for module in pkgutil.walk_packages(package.__path__, prefix=f"{MODELS_PACKAGE}."):
                importlib.import_module(module.name)
        return self._parts

    def add(self, part: Callable[..., Any]) -> None:
        # The name is the part's own (never given), so only a reloaded module registers a name again.
        self._parts[part_name(part)] = part

    def __getitem__(self, name: str) -> Callable[..., Any]:
        return self._all()[name]

    def __iter__(self) -> Iterator[str]:
        return iter(self._all())

    def __len__(self) -> int:
        return len(self._all())


#: Every registered network part by the exact ``_target_`` name a stored tree may use.
NETWORK_PARTS: Mapping[str, Callable[..., Any]] = _Parts()


def register_part(part: T) -> T:
    """Make ``part`` (a class or factory building a network or one of its parts) nameable by a stored tree.

    Use as a decorator or a module-level call in the file that defines it; it is registered under
    :func:`part_name` and returned unchanged. ``Backbone`` subclasses need no call.

    Raises:
        ValueError: for a part defined inside a function (no config can name it).
    """
    if "<locals>" in part.__qualname__:
        raise ValueError(f"{part.__qualname__} is defined inside a function: a config's _target_ cannot name it; "
                         "define it at the top level of a module")
    NETWORK_PARTS.add(part)  # type: ignore[attr-defined]
    return part


def network_part(name: str) -> Callable[..., Any]:
    """The callable registered as ``name`` (a key of :data:`NETWORK_PARTS`; KeyError otherwise)."""
    return NETWORK_PARTS[name]


def part_modules(tree: Any) -> list[str]:
    """The modules defining the registered parts a (checked) network tree names, in first-seen order.

    What a checkpoint must record so that its loader can tell which plugins the network needs
    (:func:`siamtrack.plugins.plugins_of_modules`). Targets that are not registered are skipped.
    """
    found: dict[str, None] = {}

    def walk(node: Any) -> None:
        if isinstance(node, (list, tuple)):
            for item in node:
                walk(item)
        elif isinstance(node, Mapping):
            target = node.get("_target_")
            if isinstance(target, str) and target in NETWORK_PARTS:
                found[NETWORK_PARTS[target].__module__] = None
            for value in node.values():
                walk(value)

    walk(tree)
    return list(found)

_SPECIAL_KEY = re.compile(r"^_.*_$")
_ALLOWED_SPECIAL = ("_target_", "_partial_")
# Exact types: weights_only loading yields only these, and a subclass could carry behaviour.
_SCALARS = (type(None), bool, int, float, str)


class UnsafeConfigError(ValueError):
    """A stored network tree names something outside :data:`NETWORK_PARTS` or holds non-plain data."""


def _refuse(where: str, path: str, problem: str) -> UnsafeConfigError:
    return UnsafeConfigError(f"{where}: {path} {problem}; refusing to build anything from it. Networks are "
                             f"rebuilt only from registered parts ({', '.join(sorted(NETWORK_PARTS))}); "
                             "re-export from a checkpoint written by siamtrack-train; a part of a plugin is "
                             "registered once the command line names the plugin (plugins=[mypkg])")


def check_network_tree(tree: Any, where: str, path: str = "model.net") -> None:
    """Check a stored tree completely; call nothing.

    Args:
        tree: The stored ``model.net`` node (plain dicts/lists from a checkpoint).
        where: What the tree came from, for errors (e.g. ``"checkpoint runs/a/step_4.pt"``).
        path: Dotted key path of ``tree`` in the stored config.

    Raises:
        UnsafeConfigError: naming ``where`` and the key path of the first problem.
    """
    if type(tree) in _SCALARS:
        return
    if type(tree) in (list, tuple):
        for i, item in enumerate(tree):
            check_network_tree(item, where, f"{path}[{i}]")
        return
    if type(tree) is not dict:
        raise _refuse(where, path, f"holds a {type(tree).__module__}.{type(tree).__qualname__}, not plain data")
    for key, value in tree.items():
        if type(key) is not str:
            raise _refuse(where, f"{path}[{key!r}]", "has a key that is not a string")
        sub = f"{path}.{key}"
        if _SPECIAL_KEY.match(key) and key not in _ALLOWED_SPECIAL:
            raise _refuse(where, sub, f"is a Hydra instantiation key other than {list(_ALLOWED_SPECIAL)}")
        if key == "_target_" and (type(value) is not str or value not in NETWORK_PARTS):
            raise _refuse(where, sub, f"= {value!r} is not a registered network part")
        if key == "_partial_" and type(value) is not bool:
            raise _refuse(where, sub, f"= {value!r} must be true or false")
        check_network_tree(value, where, sub)
    if "_partial_" in tree and "_target_" not in tree:
        raise _refuse(where, f"{path}._partial_", "has no _target_ beside it")


def _build(node: Any) -> Any:
    if type(node) in (list, tuple):
        return [_build(item) for item in node]
    if type(node) is not dict:
        return node
    kwargs = {k: _build(v) for k, v in node.items() if k not in _ALLOWED_SPECIAL}
    if "_target_" not in node:
        return kwargs
    if kwargs.get("pretrained") is not None:
        kwargs["pretrained"] = None  # the checkpoint's weights follow; never read a file the tree names
    target = network_part(node["_target_"])
    if node.get("_partial_", False):
        return functools.partial(target, **kwargs)
    return target(**kwargs)


def build_network(tree: Any, where: str, path: str = "model.net") -> nn.Module:
    """Rebuild a network from a stored ``_target_`` tree, children first (as Hydra does).

    Args:
        tree: Plain-data ``model.net`` node, e.g. ``checkpoint["config"]["model"]["net"]``.
        where: Its source, named in errors.
        path: Its key path, named in errors.

    Returns:
        The freshly initialised network (weights are the caller's business).

    Raises:
        UnsafeConfigError: before any call, if the tree is not made of
            registered parts and plain values only; or if it does not build a
            ``torch.nn.Module``.
    """
    check_network_tree(tree, where, path)
    if type(tree) is not dict or "_target_" not in tree or tree.get("_partial_", False):
        raise _refuse(where, path, "is not a network node (a mapping with a _target_, not _partial_)")
    net = _build(tree)
    if not isinstance(net, nn.Module):
        raise _refuse(where, f"{path}._target_", f"builds a {type(net).__name__}, not a network")
    return net
