"""Rebuild a trained network from a checkpoint's stored configuration."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from hydra.utils import instantiate
from omegaconf import OmegaConf
from torch import nn

from siamtrack.engine.checkpoint import load_checkpoint


def load_model(checkpoint: str | Path, module: str | None = None) -> tuple[nn.Module, dict[str, Any]]:
    """Instantiate ``config.model.net`` and load the checkpoint's weights.

    Args:
        checkpoint: A ``step_*.pt`` file written by the trainer.
        module: Which checkpointed network to load; ``None``: the run's
            ``model.export_module`` (ALTO: ``generator``, so its discriminator is
            never exported), else ``model``.

    Returns:
        ``(network in eval mode on CPU, the run's resolved config dict)``.
    """
    data = load_checkpoint(checkpoint)
    config = data["config"]
    module = module or config["model"].get("export_module", "model")
    if module not in data["modules"]:
        raise KeyError(f"checkpoint {checkpoint} has no network {module!r}; it has {sorted(data['modules'])}")
    net = instantiate(OmegaConf.create(config["model"]["net"]))
    net.load_state_dict(data["modules"][module])
    return net.eval(), config
