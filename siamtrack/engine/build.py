"""The composition root: a composed training config → model, task, data, optimiser, schedule, hooks, trainer.

Everything that turns the user's own composed config into training objects
happens here (Hydra ``instantiate`` on the user's config is the user's code
choice; configs loaded from checkpoints never come here, see
:mod:`siamtrack.models.registry`), and nothing else: ``siamtrack-train``,
``siamtrack-bench`` and the ``scripts/compare_*.py`` comparisons all build
through it; the compose → fit → export → evaluate pipeline the comparisons
share is :mod:`siamtrack.engine.pipeline`.
"""

from __future__ import annotations

import functools
import inspect
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from hydra.errors import InstantiationException
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf

from siamtrack.configs import compose_config
from siamtrack.engine.distributed import init_distributed
from siamtrack.engine.hooks import EMA, Hook
from siamtrack.engine.schema import check_config_keys
from siamtrack.engine.settings import ConfigError, check_int, check_number, from_settings
from siamtrack.engine.trainer import OptimizerFactory, ScheduleFactory, Trainer, TrainerConfig, resolve_device
from siamtrack.models.backbones.base import Backbone
from siamtrack.models.registry import part_modules
from siamtrack.plugins import PluginError, load_plugins, plugins_of_modules

__all__ = ["MOVED_KEYS", "TrainSettings", "build_hooks", "build_trainer", "check_data_geometry", "check_moved_keys",
           "check_response_size", "check_train_config", "compose_train_config", "network_plugins",
           "optimizer_factory", "schedule_factory"]


#: Settings that moved (issue 25) → where they are now. Passing an old one fails naming the new one.
MOVED_KEYS = {
    "model.task.warmup_steps": "schedule.warmup_steps",
    "model.task.warmup_start": "schedule.warmup_start",
    "model.task.freeze_backbone_steps": "model.hooks.freeze_backbone.steps",
    "model.task.freeze_layers": "model.hooks.freeze_backbone.layers",
    "model.task.adv_start": "model.hooks.adv_start.step",
    "optim.name": "optim=sgd|adamw (a file of configs/optim/), or optim._target_=torch.optim.<Class>",
}


def _moved(key: str) -> ConfigError:
    return ConfigError(f"{key} is no longer a setting; use {MOVED_KEYS[key]} instead")


def check_moved_keys(overrides: Sequence[str] = (), cfg: DictConfig | None = None) -> None:
    """Refuse a setting of :data:`MOVED_KEYS`, given as a Hydra override or present in a composed ``cfg``.

    Raises:
        ConfigError: naming the old key and its new place.
    """
    for override in overrides:
        if "=" in override and not override.startswith("-"):
            key = override.split("=", 1)[0].lstrip("+~")
            if key in MOVED_KEYS:
                raise _moved(key)
    for key in MOVED_KEYS if cfg is not None else ():
        if OmegaConf.select(cfg, key, default=None) is not None:
            raise _moved(key)


def compose_train_config(overrides: Sequence[str] = ()) -> DictConfig:
    """``configs/train.yaml`` composed with ``overrides`` and checked (:func:`check_train_config`).

    Raises:
        ConfigError: for a moved, unknown or bad setting, naming it, before anything is built.
    """
    check_moved_keys(overrides)
    cfg = compose_config("train", overrides)
    check_train_config(cfg)
    return cfg


def check_data_geometry(data: Any) -> tuple[int, int]:
    """``(exemplar_size, search_size)`` of ``cfg.data`` after type and range checks.

    Raises:
        ConfigError: naming ``data.exemplar_size`` / ``data.search_size`` / ``data.context``.
    """
    exemplar = check_int(data.get("exemplar_size"), "data.exemplar_size", 1)
    search = check_int(data.get("search_size"), "data.search_size", 1)
    if search <= exemplar:
        raise ConfigError(f"data.search_size={search} must exceed data.exemplar_size={exemplar} (the search "
                          "crop holds the exemplar plus the area searched around it)")
    if data.get("context") is not None:
        check_number(data.get("context"), "data.context", 0.0, low_open=True)
    return exemplar, search


def check_response_size(model: torch.nn.Module, exemplar: int, search: int) -> int:
    """The network's score-map side for these crops; :class:`ConfigError` unless it is at least 1.

    Also refuses an exemplar smaller than a backbone's receptive field (no feature map at all).
    """
    for backbone in (m for m in model.modules() if isinstance(m, Backbone)):
        side = backbone.feature_size(exemplar)
        if side < 1:
            raise ConfigError(f"data.exemplar_size={exemplar} is too small for {type(backbone).__name__}: its "
                              f"feature map would have side {side}; use a larger exemplar crop")
    try:
        size = int(model.response_size(exemplar, search))
    except (ValueError, RuntimeError, ZeroDivisionError) as exc:
        raise ConfigError(f"data.exemplar_size={exemplar} / data.search_size={search} do not fit the network "
                          f"({exc})") from exc
    if size < 1:
        raise ConfigError(f"data.exemplar_size={exemplar} and data.search_size={search} give a score map of side "
                          f"{size} on this network (stride {model.total_stride}); make the search crop larger")
    return size


def _partial(node: dict[str, Any], where: str) -> functools.partial:
    """``instantiate(node)`` as a factory, a failure named as ``where``."""
    if not isinstance(node.get("_target_"), str):
        raise ConfigError(f"{where}._target_ is missing: it names the callable, e.g. torch.optim.SGD")
    try:
        return instantiate(node, _partial_=True)
    except InstantiationException as exc:
        raise ConfigError(f"{where}: {exc}") from exc


def optimizer_factory(optim: Mapping[str, Any]) -> OptimizerFactory:
    """The ``optim`` config (``configs/optim/*.yaml``) as ``factory(param_groups) -> torch.optim.Optimizer``.

    Every key but ``_target_``, ``_partial_`` and ``lr_end`` (the schedule's final
    rate) is an argument of the optimiser class.

    Raises:
        ConfigError: naming ``optim.<key>`` for a bad value, an argument the
            class does not take, or a ``_target_`` that is no optimiser.
    """
    node = OmegaConf.to_container(optim, resolve=True) if isinstance(optim, DictConfig) else dict(optim)
    for key in ("lr", "lr_end"):
        check_number(node.get(key), f"optim.{key}", 0.0, low_open=True)
    if "momentum" in node:
        check_number(node["momentum"], "optim.momentum", 0.0, 1.0)
    if "weight_decay" in node:
        check_number(node["weight_decay"], "optim.weight_decay", 0.0)
    node.pop("lr_end")
    factory = _partial(node, "optim")
    if not (inspect.isclass(factory.func) and issubclass(factory.func, torch.optim.Optimizer)):
        raise ConfigError(f"optim._target_={node['_target_']!r} is not a torch.optim.Optimizer class")
    try:
        inspect.signature(factory.func).bind([], **factory.keywords)
    except TypeError as exc:
        raise ConfigError(f"optim: {exc}; the keys of optim other than lr_end are arguments of "
                          f"{node['_target_']}") from exc
    return factory


def schedule_factory(schedule: Mapping[str, Any], max_steps: int) -> ScheduleFactory:
    """The ``schedule`` config (``configs/schedule/*.yaml``) as ``factory(total_steps) -> multiplier``.

    It is called once with ``max_steps`` here, so a bad setting fails before anything is built.

    Raises:
        ConfigError: naming ``schedule.<key>``.
    """
    node = OmegaConf.to_container(schedule, resolve=True) if isinstance(schedule, DictConfig) else dict(schedule)
    factory = _partial(node, "schedule")
    try:
        factory(max_steps)
    except TypeError as exc:
        raise ConfigError(f"schedule: {exc} ({node['_target_']} takes total_steps and its settings)") from exc
    return factory


def _hook(node: Any, where: str) -> Hook:
    if not isinstance(node, dict) or not isinstance(node.get("_target_"), str):
        raise ConfigError(f"{where} must be a mapping with a _target_ naming a siamtrack.engine.hooks.Hook class")
    try:
        hook = instantiate(node)
    except InstantiationException as exc:
        raise ConfigError(f"{where}: {exc}") from exc
    if not isinstance(hook, Hook):
        raise ConfigError(f"{where}._target_={node['_target_']!r} builds a {type(hook).__name__}, "
                          "not a siamtrack.engine.hooks.Hook")
    return hook


def build_hooks(cfg: DictConfig, trainer_cfg: TrainerConfig, trainer_hooks: Any) -> list[Hook]:
    """The run's hooks beyond the built-in ones.

    In order: the family recipe's ``model.hooks`` (a mapping, e.g. SiamRPN's
    ``freeze_backbone``), the user's ``trainer.hooks`` (a list) and the
    :class:`~siamtrack.engine.hooks.EMA` of ``trainer.ema`` on the network
    ``model.export_module``. The trainer orders them by priority.
    """
    family = cfg.model.get("hooks") or {}
    family = OmegaConf.to_container(family, resolve=True) if isinstance(family, DictConfig) else family
    if not isinstance(family, dict):
        raise ConfigError("model.hooks must be a mapping of name -> {_target_: ..., ...}")
    if not isinstance(trainer_hooks, list):
        raise ConfigError("trainer.hooks must be a list of {_target_: ..., ...} entries")
    hooks = []
    for name, node in family.items():
        hooks.append(_hook(node, f"model.hooks.{name}"))
        hooks[-1].name = name  # its checkpoint state is kept under this key (Hook.name)
    hooks += [_hook(node, f"trainer.hooks[{i}]") for i, node in enumerate(trainer_hooks)]
    if trainer_cfg.ema:
        hooks.append(EMA(trainer_cfg.ema, module=cfg.model.get("export_module", "model")))
    return hooks


@dataclass(frozen=True)
class TrainSettings:
    """What :func:`check_train_config` read from a composed config, checked and ready to build with.

    Attributes:
        trainer: The loop's settings.
        trainer_hooks: ``trainer.hooks`` (``_target_`` entries, instantiated by :func:`build_hooks`).
        optimizer: ``optim`` as a factory.
        schedule: ``schedule`` as a factory.
        exemplar_size, search_size: The training crops.
    """

    trainer: TrainerConfig
    trainer_hooks: list[Any]
    optimizer: OptimizerFactory
    schedule: ScheduleFactory
    exemplar_size: int
    search_size: int


def check_train_config(cfg: DictConfig) -> TrainSettings:
    """Every check of a composed training config that needs nothing built, in the order a user would fix them.

    The config's ``plugins`` are imported first (:func:`siamtrack.plugins.load_plugins`), so
    their parts, readers and hooks are known to every check. Then moved keys, unknown keys
    (:func:`siamtrack.engine.schema.check_config_keys`),
    ``seed``, the types and ranges of ``trainer.*``, ``optim.*`` (its keys
    against the optimiser class), ``schedule.*`` and the data crop sizes.
    ``siamtrack-train`` runs it before Hydra writes the run folder,
    :func:`compose_train_config` right after composing, :func:`build_trainer`
    first of all.

    Raises:
        ConfigError: naming the setting.
    """
    try:
        load_plugins(cfg.get("plugins"))
    except PluginError as exc:
        raise ConfigError(str(exc)) from exc
    check_moved_keys(cfg=cfg)
    check_config_keys(cfg)
    check_int(cfg.get("seed"), "seed", 0)
    settings = OmegaConf.to_container(cfg.trainer, resolve=True)
    trainer_hooks = settings.pop("hooks", None) or []
    trainer = from_settings(TrainerConfig, settings, "trainer")
    optimizer = optimizer_factory(cfg.optim)
    schedule = schedule_factory(cfg.schedule, trainer.max_steps)
    exemplar, search = check_data_geometry(cfg.data)
    return TrainSettings(trainer, trainer_hooks, optimizer, schedule, exemplar, search)


def network_plugins(model_cfg: Any, task: Any) -> list[str]:
    """The plugins a checkpoint of this run must record: those defining its network's parts or its task.

    Args:
        model_cfg: The composed ``model`` node (its ``net`` tree names the parts).
        task: The built task (its class gives the head type an export needs).
    """
    net = OmegaConf.to_container(model_cfg.net, resolve=True) if isinstance(model_cfg, DictConfig) else model_cfg["net"]
    return plugins_of_modules([*part_modules(net), type(task).__module__])


def build_trainer(cfg: DictConfig, run_dir: str | Path) -> Trainer:
    """Assemble model, task, data, optimiser, schedule, hooks and trainer from a composed config.

    Settings are checked first (:func:`check_train_config`, then the network's
    score size), so a bad value fails naming itself before any data is built.
    Under ``torchrun`` this joins the process group first; every rank builds
    the same initial weights from ``cfg.seed`` (DDP also broadcasts rank 0's).

    Raises:
        ConfigError: naming the setting.
    """
    checked = check_train_config(cfg)
    dist = init_distributed(resolve_device(checked.trainer.device))
    torch.manual_seed(cfg.seed)
    model = instantiate(cfg.model.net)  # the user's own composed config, not data read from a file
    check_response_size(model, checked.exemplar_size, checked.search_size)
    task = instantiate(cfg.model.task)(model=model)
    train_set = instantiate(cfg.data.train)
    val_set = instantiate(cfg.data.val) if cfg.data.get("val") is not None else None
    hooks = build_hooks(cfg, checked.trainer, checked.trainer_hooks)
    return Trainer(task, train_set, val_set, checked.trainer, checked.optimizer, checked.schedule, run_dir,
                   config=OmegaConf.to_container(cfg, resolve=True), seed=cfg.seed, dist=dist, hooks=hooks,
                   plugins=network_plugins(cfg.model, task))


#: What moved from here to :mod:`siamtrack.engine.pipeline` (issue 37); old imports still work, with a warning.
_MOVED_TO_PIPELINE = ("RunRecord", "train_export_evaluate")


def __getattr__(name: str) -> Any:
    if name in _MOVED_TO_PIPELINE:
        warnings.warn(f"siamtrack.engine.build.{name} moved to siamtrack.engine.pipeline.{name}; import it from there",
                      DeprecationWarning, stacklevel=2)
        from siamtrack.engine import pipeline

        return getattr(pipeline, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
