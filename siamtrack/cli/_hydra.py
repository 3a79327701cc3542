"""Shared Hydra entry-point plumbing for the ``siamtrack-*`` console scripts."""

from __future__ import annotations

from pathlib import Path
from typing import Callable

import hydra

from siamtrack.configs import CONFIG_DIR


def run_hydra(task: Callable, config_name: str) -> None:
    """Run ``task(cfg)`` as a Hydra app composed from ``configs/<config_name>.yaml``."""
    if not Path(CONFIG_DIR, f"{config_name}.yaml").is_file():
        raise SystemExit(f"config {config_name}.yaml not found in {CONFIG_DIR}; "
                         "install siamtrack editable from its repository (pip install -e .) "
                         "or set SIAMTRACK_CONFIG_DIR")
    hydra.main(config_path=CONFIG_DIR, config_name=config_name, version_base="1.3")(task)()
