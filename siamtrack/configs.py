"""Where siamtrack's Hydra configs live, and composing them outside a Hydra app.

Torch-free on purpose: every console app (the runtime's ``siamtrack-track``
included) finds its config folder here.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Sequence

from omegaconf import DictConfig

__all__ = ["CONFIG_DIR", "compose_config"]

#: Where the Hydra configs live: ``$SIAMTRACK_CONFIG_DIR`` or the repository's ``configs/``.
CONFIG_DIR = os.environ.get("SIAMTRACK_CONFIG_DIR") or str(Path(__file__).resolve().parents[1] / "configs")


def compose_config(config_name: str, overrides: Sequence[str] = ()) -> DictConfig:
    """``configs/<config_name>.yaml`` composed with Hydra ``overrides`` (no Hydra run, no output folder).

    Composition reads the YAML on disk at call time.
    """
    from hydra import compose, initialize_config_dir

    with initialize_config_dir(config_dir=CONFIG_DIR, version_base="1.3"):
        return compose(config_name, overrides=list(overrides))
