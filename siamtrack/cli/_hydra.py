"""Shared Hydra entry-point plumbing for the ``siamtrack-*`` console scripts.

The config folder is found by :mod:`siamtrack.configs`. Every app's config has
``plugins: []``: :func:`run_hydra` imports those modules
(:func:`siamtrack.plugins.load_plugins`) before the app's task sees the config.
"""

from __future__ import annotations

import functools
import importlib.util
import sys
from importlib.resources.abc import Traversable
from pathlib import Path
from typing import Callable

import hydra
from hydra.core.config_store import ConfigStore
from hydra.experimental.callback import Callback
from omegaconf import DictConfig, OmegaConf

from siamtrack.configs import CONFIG_DIR, CONFIG_ENV, CONFIG_ORIGIN, CONFIG_PACKAGE, CONFIG_PATH, CONFIG_ROOT
from siamtrack.plugins import PluginError, load_plugins

#: Top-level modules of the ``train`` extra; the apps that train, export or import need all of them.
TRAIN_MODULES = ("torch", "torchvision", "tensorboard", "onnx", "onnxscript")
TRAIN_INSTALL = "pip install 'siamtrack[train]'"


def require_train_extra(prog: str) -> None:
    """Exit with the install line when the ``train`` extra (torch, onnx, ...) is missing.

    Args:
        prog: What needs it, for the message (``siamtrack-train``, ``siamtrack-data preview``).

    Raises:
        SystemExit: naming the missing modules and ``pip install 'siamtrack[train]'``.
    """
    missing = [name for name in TRAIN_MODULES if importlib.util.find_spec(name) is None]
    if missing:
        raise SystemExit(f"{prog} needs the train extra ({', '.join(missing)} not installed): {TRAIN_INSTALL}")


def _config_file(config_name: str) -> Traversable | None:
    """``<config root>/<config_name>.yaml`` if it exists."""
    if CONFIG_ROOT is None:
        return None
    path = CONFIG_ROOT.joinpath(f"{config_name}.yaml")
    return path if path.is_file() else None


def _check_config(config_name: str) -> Traversable:
    """The primary config file, or :class:`SystemExit` saying where it was looked for and what to do."""
    path = _config_file(config_name)
    if path is None:
        where = CONFIG_DIR if CONFIG_ROOT is not None else f"{CONFIG_PACKAGE} (not installed)"
        raise SystemExit(f"config {config_name}.yaml not found in {where} (from {CONFIG_ORIGIN}); reinstall "
                         f"siamtrack (its wheel carries the configs) or set {CONFIG_ENV} to a folder holding "
                         f"{config_name}.yaml")
    return path


def app_groups(config_name: str) -> dict[str, list[str]]:
    """The config groups an app's primary config composes, with their options.

    Args:
        config_name: Primary config (``train`` for ``configs/train.yaml``).

    Returns:
        Group → sorted option names, for the non-Hydra groups named in the
        config's ``defaults`` list (``optional`` / ``override`` stripped), in
        that order; empty for a config that composes no group.
    """
    defaults = OmegaConf.create(_check_config(config_name).read_text(encoding="utf-8")).get("defaults") or []
    groups: dict[str, list[str]] = {}
    for entry in defaults:
        if not isinstance(entry, DictConfig):
            continue  # _self_ or a plain config name
        for key in entry:
            group = str(key).removeprefix("optional ").removeprefix("override ").split("@")[0].strip()
            if group == "hydra" or group.startswith("hydra/"):
                continue
            folder = CONFIG_ROOT.joinpath(group)
            options = [f.name[:-5] for f in folder.iterdir() if f.name.endswith(".yaml")] if folder.is_dir() else []
            groups[group] = sorted(options)
    return groups


def format_groups(config_name: str) -> str:
    """:func:`app_groups` as ``group: a, b, c`` lines (a note when there are none)."""
    groups = app_groups(config_name)
    if not groups:
        return f"(none: configs/{config_name}.yaml composes no group; override its keys, listed below)"
    return "\n".join(f"{group}: {', '.join(options)}" for group, options in groups.items())


def _usage_comment(config_name: str) -> str:
    """The comment block that opens ``configs/<config_name>.yaml`` (each app's usage), without the ``#``."""
    lines = []
    for line in _check_config(config_name).read_text(encoding="utf-8").splitlines():
        if not line.startswith("#"):
            break
        lines.append(line[1:].removeprefix(" "))
    return "\n".join(lines)


def _literal(text: str) -> str:
    """``text`` escaped for a help template: OmegaConf resolves ``${...}``, then ``string.Template`` ``$NAME``."""
    return text.replace("$", "$$").replace("${", "\\${")


def _help_node(prog: str, config_name: str) -> dict[str, str]:
    """A ``hydra/help`` config for ``prog``: its usage, its own groups, the composed config (``$CONFIG``)."""
    return {
        "app_name": prog,
        "header": _literal(_usage_comment(config_name)),
        "footer": f"Hydra's own options and groups: {prog} --hydra-help",
        "template": ("${hydra.help.header}\n\n"
                     f"== Configuration groups of {prog} (group=option) ==\n{_literal(format_groups(config_name))}\n\n"
                     f"== Config (configs/{config_name}.yaml; override any key: key=value) ==\n$CONFIG\n"
                     "${hydra.help.footer}\n"),
    }


def _raise_parse_error(message: str) -> None:
    raise ValueError(message)


def _with_app_help(argv: list[str], config_name: str) -> list[str]:
    """``argv`` with a ``hydra/help=<this app's help>`` override when it asks for ``--help`` / ``-h``.

    Hydra's default help lists every group of the search path (train.yaml's
    model/data/optim/trainer for every app); this one lists the app's own.
    Hydra's parser takes its overrides as one run of positional arguments,
    so the new one goes just before the first override given (first when
    there is none): every command line Hydra accepted is accepted unchanged.
    """
    if not any(arg in ("--help", "-h") for arg in argv[1:]):
        return argv
    try:
        from hydra._internal.utils import get_args_parser  # Hydra's own command-line grammar (1.0 to 1.3)
    except ImportError:
        return argv  # another Hydra: its default help
    parser = get_args_parser()
    parser.error = _raise_parse_error  # no message here: Hydra reports a bad command line itself
    try:
        given = list(parser.parse_args(argv[1:]).overrides)
    except ValueError:
        return argv
    args = argv[1:]
    at = next((i for i in range(len(args)) if args[i:i + len(given)] == given), 0) if given else 0
    prog = Path(argv[0]).name  # a console script, or run_subcommand's "siamtrack-bench data"
    if not prog.startswith("siamtrack-"):
        prog = f"siamtrack-{config_name}"  # python -m siamtrack.cli.<app>
    name = f"siamtrack_{config_name}"
    ConfigStore.instance().store(group="hydra/help", name=name, node=_help_node(prog, config_name),
                                 provider="siamtrack")
    return [argv[0], *args[:at], f"hydra/help={name}", *args[at:]]


class OutputFolderCheck(Callback):
    """Hydra callback: an app whose ``hydra.run.dir`` is its ``output`` setting refuses an output that cannot be
    a folder (a file, or a path below one) in one ``error:`` line, before Hydra's own ``mkdir`` fails on it.

    Args:
        key: The app's setting that ``hydra.run.dir`` is made of, named in the message.
    """

    def __init__(self, key: str = "output") -> None:
        self.key = key

    def on_run_start(self, config: DictConfig, **kwargs) -> None:
        run_dir = OmegaConf.select(config, "hydra.run.dir")
        if not run_dir:
            return
        path = Path(str(run_dir))
        blocking = next((p for p in (path, *path.parents) if p.exists()), None)
        if blocking is not None and not blocking.is_dir():
            where = "is a file" if blocking == path else f"lies below the file {blocking}"
            print(f"error: {self.key}={path} {where}, not a folder; give {self.key}= a folder (created if missing)",
                  file=sys.stderr)
            sys.exit(1)


def with_plugins(task: Callable[[DictConfig], object]) -> Callable[[DictConfig], object]:
    """``task`` after the config's ``plugins`` are imported; a plugin that cannot be is one ``error:`` line (exit 1).

    ``functools.wraps`` keeps the task's module, from which Hydra names the job (and its log file).
    """
    @functools.wraps(task)
    def run(cfg: DictConfig) -> object:
        try:
            load_plugins(cfg.get("plugins"))
        except PluginError as exc:
            print(f"error: {exc}", file=sys.stderr)
            sys.exit(1)
        return task(cfg)

    return run


def run_hydra(task: Callable, config_name: str) -> None:
    """Run ``task(cfg)`` as a Hydra app composed from ``configs/<config_name>.yaml``, its plugins imported first."""
    _check_config(config_name)
    sys.argv = _with_app_help(sys.argv, config_name)
    hydra.main(config_path=CONFIG_PATH, config_name=config_name, version_base="1.3")(with_plugins(task))()
