"""Rebuild a trained network from a checkpoint, through the package's own registry only."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch
from torch import nn

from siamtrack.engine.checkpoint import CheckpointError, load_checkpoint
from siamtrack.export.bounded_build import build_checked, file_values
from siamtrack.models.registry import build_network
from siamtrack.plugins import check_required_plugins


def network_from_config(config: dict[str, Any], where: str) -> nn.Module:
    """A freshly initialised ``config["model"]["net"]`` from a stored (untrusted) run config.

    Args:
        config: A run's resolved config as stored in a checkpoint (plain data).
        where: Its source for errors, e.g. ``"checkpoint runs/a/step_4.pt"``.

    Raises:
        CheckpointError: if the config has no ``model.net``.
        siamtrack.models.registry.UnsafeConfigError: if the tree names anything
            but siamtrack's registered parts or holds non-plain values (nothing is called then).
    """
    model = config.get("model") if isinstance(config, dict) else None
    if not isinstance(model, dict) or "net" not in model:
        raise CheckpointError(f"{where}: its config has no model.net to rebuild the network from")
    return build_network(model["net"], where)


def exported_weights(modules: dict[str, Any], module: str) -> str:
    """The entry of a checkpoint's ``modules`` that is exported for network ``module``.

    Its exponential moving average (``<module>_ema``, written when the run had
    ``trainer.ema`` on) when the checkpoint has one, else the trained weights.
    """
    average = f"{module}_ema"
    return average if average in modules else module


def load_network(checkpoint: str | Path, module: str | None = None) -> tuple[nn.Module, dict[str, Any], str]:
    """Rebuild ``config.model.net`` through :func:`~siamtrack.models.registry.build_network` and load the weights.

    The checkpoint is untrusted data: it loads with ``torch.load(weights_only=True)``
    and its stored network tree may name only siamtrack's registered parts
    (never Hydra ``instantiate``, which would call whatever the file names).

    Args:
        checkpoint: A ``step_*.pt`` file written by the trainer.
        module: Which checkpointed network to load; ``None``: the run's
            ``model.export_module`` (ALTO: ``generator``, so its discriminator is
            never exported), else ``model``. Its weight average is loaded when
            the checkpoint has one (:func:`exported_weights`).

    Returns:
        ``(network in eval mode on CPU, the run's resolved config dict, the
        entry of the checkpoint's modules that was loaded, e.g. "model_ema")``.

    Raises:
        siamtrack.plugins.PluginError: for a checkpoint whose recorded plugins this process has not loaded.
        CheckpointError: for a missing, corrupt, non-plain or non-finite checkpoint, or weights whose
            names or shapes differ from the network its config describes (checked on the ``meta``
            device before the network is allocated, :func:`~siamtrack.export.bounded_build.build_checked`).
        siamtrack.models.registry.UnsafeConfigError: for a network tree outside the registry.
        KeyError: if the checkpoint lacks the network ``module``.
    """
    return network_from_checkpoint(load_checkpoint(checkpoint), f"checkpoint {checkpoint}", module)


def network_from_checkpoint(data: dict[str, Any], where: str,
                            module: str | None = None) -> tuple[nn.Module, dict[str, Any], str]:
    """:func:`load_network` on a checkpoint payload already loaded with ``load_checkpoint`` (errors name ``where``).

    The plugins the checkpoint records (its network's parts come from them) must have been named on
    the command line, i.e. loaded by :func:`siamtrack.plugins.load_plugins`: nothing is imported
    because the file names it. The network is then measured on the ``meta`` device: its tensor names
    and shapes must be those of the stored weights, so a config whose sizes were changed (``width:
    64`` beside a narrow net's tensors) fails naming the file before anything of that size is allocated.

    Raises:
        siamtrack.plugins.PluginError: naming the recorded plugins that were not loaded.
    """
    check_required_plugins(data.get("plugins"), where)
    config = data["config"]
    model = config.get("model") if isinstance(config, dict) else None
    module = module or (model.get("export_module", "model") if isinstance(model, dict) else "model")
    if not isinstance(module, str) or module not in data["modules"]:
        raise KeyError(f"{where} has no network {module!r}; it has {sorted(data['modules'])}")
    weights = exported_weights(data["modules"], module)
    state = data["modules"][weights]
    if not isinstance(state, dict) or not all(isinstance(v, torch.Tensor) for v in state.values()):
        raise CheckpointError(f"{where}: modules.{weights} is not a state dict (a mapping of names to tensors)")
    net = build_checked(lambda: network_from_config(config, where), where, file_values(state.values()),
                        expected=state, error=CheckpointError)
    net.load_state_dict(state)
    return net.eval(), config, weights


def load_model(checkpoint: str | Path, module: str | None = None) -> tuple[nn.Module, dict[str, Any]]:
    """:func:`load_network` without the name of the loaded weights: ``(network in eval mode, config)``."""
    net, config, _ = load_network(checkpoint, module)
    return net, config
