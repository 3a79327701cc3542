"""The training config's schema: which keys each node may hold, checked as soon as the config is composed.

Hydra's struct mode refuses ``trainer.typo=1``, but not a key that a YAML file
adds (an experiment's ``trainr:``) or that is given with ``+``
(``+model.net.backbone.widht=0.5``): those failed late, as a ``TypeError``
inside ``instantiate``, or never. :func:`check_config_keys` walks the composed
config before anything is built:

* the top level, ``trainer`` and ``model`` have fixed keys: :data:`TRAIN_KEYS`,
  the fields of :class:`~siamtrack.engine.trainer.TrainerConfig` (plus
  ``hooks``) and :data:`MODEL_KEYS`;
* every ``_target_`` node under ``model``, ``data`` and ``trainer.hooks`` may
  hold only the keyword arguments of the callable it names
  (:func:`accepted_keys`), besides Hydra's ``_name_`` keys. ``optim`` and
  ``schedule`` are checked against their callables by their factories in
  :mod:`siamtrack.engine.build`; their values are plain arguments, so a
  ``_target_`` nested inside them is refused here, before anything is called;
* ``model.input`` may hold the keys of a bundle's ``input`` block, and
  ``model.tracker`` only the keys the runtime tracker of the task's head type
  reads (:func:`siamtrack.runtime.registry.tracker_keys`): they go into the
  exported bundle, where a misspelt one would be ignored and its default used.

Looking a callable up runs no code that the config names and the run would not
run anyway: a network part is found through the registry's exact names
(:func:`siamtrack.models.registry.network_part`), any other target only inside
the siamtrack package or a plugin the command line named (``plugins=[mypkg]``,
:func:`siamtrack.plugins.is_trusted_target`: their modules, imported as
``instantiate`` would import them; the callable is inspected, never called). A
target outside those, such as a hook of a module not named in ``plugins``, is
not looked up here: ``instantiate`` reports a bad key when it builds it. A
``model.net`` target must be a registered network part (siamtrack's, or a
plugin's), since ``siamtrack-export`` rebuilds the network from registered parts
only: anything else fails here, before training, not after it.
"""

from __future__ import annotations

import inspect
import re
from collections.abc import Callable
from dataclasses import fields
from typing import Any

from hydra.utils import get_object
from omegaconf import DictConfig, OmegaConf

from siamtrack.engine.settings import ConfigError, unknown_keys
from siamtrack.engine.trainer import TrainerConfig
from siamtrack.models.registry import NETWORK_PARTS, network_part
from siamtrack.plugins import is_trusted_target
from siamtrack.runtime.bundle import INPUT_KEYS
from siamtrack.runtime.registry import tracker_keys

__all__ = ["APP_KEYS", "MODEL_KEYS", "TRAINER_KEYS", "TRAIN_KEYS", "accepted_keys", "check_config_keys"]

#: Top-level keys of ``configs/train.yaml``: its own and its groups'.
TRAIN_KEYS = ("plugins", "run_name", "seed", "model", "data", "optim", "schedule", "trainer")
#: Top-level keys the apps add, accepted but never suggested: Hydra's own node (inside an app) and
#: ``cli``, the options of a ``siamtrack-data`` / ``siamtrack-bench`` sub-command (``+cli.<key>``).
APP_KEYS = ("hydra", "cli")
#: Keys of ``model`` (``configs/model/*.yaml``): the network and task (built by
#: :func:`~siamtrack.engine.build.build_trainer`), the family's hooks, and what the export reads.
MODEL_KEYS = ("family", "net", "task", "hooks", "input", "tracker", "export_module")
#: Keys of ``trainer``: the loop's settings and the hooks from config.
TRAINER_KEYS = tuple(f.name for f in fields(TrainerConfig)) + ("hooks",)

_HYDRA_KEY = re.compile(r"^_.+_$")  # _target_, _partial_, _recursive_, _convert_, _args_
_ARGUMENT_KINDS = (inspect.Parameter.POSITIONAL_OR_KEYWORD, inspect.Parameter.KEYWORD_ONLY)

#: ``find(target, where)`` → the callable a ``_target_`` names, or ``None`` when it is not looked up.
Finder = Callable[[str, str], Any]


def accepted_keys(target: Callable) -> frozenset[str] | None:
    """The keyword arguments ``target`` takes, or ``None`` when that cannot be told.

    A callable with ``**kwargs`` lists what they take in a ``keyword_options``
    attribute (the pair datasets do: their options are dataclass fields,
    :func:`siamtrack.data.augment.option_names`); without one it takes anything.
    """
    try:
        parameters = inspect.signature(target).parameters.values()
    except (TypeError, ValueError):  # a builtin without a signature
        return None
    names = {p.name for p in parameters if p.kind in _ARGUMENT_KINDS}
    if any(p.kind is inspect.Parameter.VAR_KEYWORD for p in parameters):
        extra = getattr(target, "keyword_options", None)
        if extra is None:
            return None
        names |= set(extra)
    return frozenset(names)


def _network_part(target: str, where: str) -> Any:
    """The registered part ``target`` names; anything else in ``model.net`` is refused (export could not rebuild it)."""
    if target not in NETWORK_PARTS and is_trusted_target(target):
        _own_callable(target, where)  # a part registers when its module is imported, as instantiate would
    if target in NETWORK_PARTS:
        return network_part(target)
    if is_trusted_target(target):
        raise ConfigError(f"{where}={target!r} is not a network part: siamtrack-export rebuilds networks from "
                          "registered parts only; subclass siamtrack.models.backbones.Backbone (registered by "
                          "being one) or decorate it with siamtrack.models.registry.register_part")
    raise ConfigError(f"{where}={target!r} is neither siamtrack's nor a plugin's: name its package on the command "
                      f"line, plugins=[{target.split('.')[0]}], so its parts are registered (siamtrack-export "
                      "rebuilds networks from registered parts only)")


def _own_callable(target: str, where: str) -> Any:
    if not is_trusted_target(target):
        return None
    try:
        return get_object(target)
    except (ImportError, AttributeError, ValueError) as exc:
        cause = exc.__cause__  # Hydra chains what failed inside the import
        misspelt = cause is None or (isinstance(cause, ModuleNotFoundError) and target.startswith(cause.name or ""))
        if not misspelt:  # the module exists but failed to load (a dependency that cannot import, say)
            raise ConfigError(f"{where}={target!r} cannot be loaded: {cause}") from exc
        raise ConfigError(f"{where}={target!r} names nothing in siamtrack or its plugins ({exc}); check the "
                          "spelling") from exc


def _check_fixed(node: Any, path: str, valid: tuple[str, ...], what: str, unlisted: tuple[str, ...] = ()) -> None:
    """The keys of ``node`` (at key ``path``) against ``valid`` (suggested) and ``unlisted`` (accepted)."""
    if isinstance(node, dict):
        for key in node:
            if key not in valid and key not in unlisted:
                raise unknown_keys([f"{path}.{key}" if path else str(key)], valid, what)


def _check_targets(node: Any, path: str, find: Finder) -> None:
    """Every ``_target_`` node in ``node`` (at key ``path``) against the callable ``find`` gives for it."""
    if isinstance(node, list):
        for i, item in enumerate(node):
            _check_targets(item, f"{path}[{i}]", find)
        return
    if not isinstance(node, dict):
        return
    target = node.get("_target_")
    if isinstance(target, str) and "${" not in target:  # an interpolated target is known only once resolved
        callable_ = find(target, f"{path}._target_")
        valid = accepted_keys(callable_) if callable_ is not None else None
        if valid is not None:
            for key in node:
                if not _HYDRA_KEY.match(key) and key not in valid:
                    raise unknown_keys([f"{path}.{key}"], valid, f"an argument of {target}")
    for key, value in node.items():
        _check_targets(value, f"{path}.{key}", find)


def _refuse_nested_targets(node: Any, path: str, what: str) -> None:
    """``node`` (at key ``path``) holds plain arguments only: a ``_target_`` below its top level is refused."""
    children = node.items() if isinstance(node, dict) else enumerate(node) if isinstance(node, list) else ()
    for key, value in children:
        sub = f"{path}[{key}]" if isinstance(node, list) else f"{path}.{key}"
        if isinstance(value, dict) and "_target_" in value:
            raise ConfigError(f"{sub}._target_: the values of {what} are plain arguments of its own _target_, "
                              "not objects to build; give a number, string or list")
        _refuse_nested_targets(value, sub, what)


def _check_model_blocks(model: dict[str, Any]) -> None:
    """``model.input`` and ``model.tracker`` against what the runtime reads from the exported bundle."""
    _check_fixed(model.get("input"), "model.input", INPUT_KEYS, "an input setting of a bundle")
    task = model.get("task")
    target = task.get("_target_") if isinstance(task, dict) else None
    if not isinstance(target, str) or "${" in target:
        return
    head_type = getattr(_own_callable(target, "model.task._target_"), "head_type", "")
    keys = tracker_keys(head_type) if head_type else None
    if keys is not None:
        _check_fixed(model.get("tracker"), "model.tracker", keys,
                     f"a tracker setting the runtime reads for a {head_type!r} head ({target})")


def check_config_keys(cfg: DictConfig) -> None:
    """Refuse a key the composed training config cannot have, before anything is built.

    Args:
        cfg: ``configs/train.yaml`` as composed (inside an app with its ``hydra`` node, or without).

    Raises:
        ConfigError: naming the full key, the key probably meant and the valid ones, e.g.
            ``trainr: not a key of the training config (did you mean trainer?); valid: data, model, ...``.
    """
    tree = OmegaConf.to_container(cfg, resolve=False)  # keys only: nothing needs resolving
    _check_fixed(tree, "", TRAIN_KEYS, "a key of the training config", APP_KEYS)
    trainer, model = tree.get("trainer"), tree.get("model")
    _check_fixed(trainer, "trainer", TRAINER_KEYS, "a trainer setting")
    _check_fixed(model, "model", MODEL_KEYS, "a model key")
    if isinstance(model, dict):
        _check_model_blocks(model)
        _check_targets(model.get("net"), "model.net", _network_part)
        _check_targets(model.get("task"), "model.task", _own_callable)
        _check_targets(model.get("hooks"), "model.hooks", _own_callable)
    _check_targets(tree.get("data"), "data", _own_callable)
    for group in ("optim", "schedule"):
        _refuse_nested_targets(tree.get(group), group, group)
    if isinstance(trainer, dict):
        _check_targets(trainer.get("hooks"), "trainer.hooks", _own_callable)
