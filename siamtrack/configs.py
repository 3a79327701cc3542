"""Where siamtrack's Hydra configs live, and composing them outside a Hydra app.

Torch-free on purpose: every console app (the runtime's ``siamtrack-track``
included) and the composition root (:mod:`siamtrack.engine.build`) find the
config folder here. First match wins:

1. ``$SIAMTRACK_CONFIG_DIR``: a folder; a relative path is taken from the
   current directory (Hydra would take it from this file's folder).
2. The source checkout this package was imported from (``<repo>/configs``
   next to ``<repo>/pyproject.toml``): a ``PYTHONPATH=<repo>`` run reads its
   own checkout even when the environment holds an install of another one.
3. The installed package :data:`CONFIG_PACKAGE`, Hydra's ``pkg://`` search
   path. The wheel carries the repository's top-level ``configs/`` under that
   name; an editable install maps the name onto the live ``configs/``.
"""

from __future__ import annotations

import os
from importlib import resources
from importlib.resources.abc import Traversable
from pathlib import Path
from typing import Sequence

from omegaconf import DictConfig

__all__ = ["CONFIG_DIR", "CONFIG_ENV", "CONFIG_ORIGIN", "CONFIG_PACKAGE", "CONFIG_PATH", "CONFIG_ROOT",
           "compose_config"]

#: Environment variable naming a config folder to use instead of the packaged one.
CONFIG_ENV = "SIAMTRACK_CONFIG_DIR"
#: Import name under which the wheel carries ``configs/`` (setup.py maps it onto the folder).
CONFIG_PACKAGE = "siamtrack_configs"


def _config_location() -> tuple[str, Traversable | None, str]:
    """``(Hydra config_path, the folder it names or None, where it came from)`` (see the module docstring)."""
    env = os.environ.get(CONFIG_ENV)
    if env:
        path = Path(env).expanduser().resolve()  # relative: from the current directory
        return str(path), path, f"{CONFIG_ENV}={env}"
    checkout = Path(__file__).resolve().parents[1]
    if (checkout / "pyproject.toml").is_file() and (checkout / "configs").is_dir():
        return str(checkout / "configs"), checkout / "configs", "the source checkout"
    try:
        root = resources.files(CONFIG_PACKAGE)
    except ModuleNotFoundError:
        root = None
    return f"pkg://{CONFIG_PACKAGE}", root, f"the installed package {CONFIG_PACKAGE}"


#: Hydra's ``config_path`` for every app: an absolute folder or ``pkg://siamtrack_configs``.
CONFIG_PATH, CONFIG_ROOT, CONFIG_ORIGIN = _config_location()
#: The config folder as a filesystem path (for ``hydra.initialize_config_dir`` in tests and scripts).
CONFIG_DIR = str(CONFIG_ROOT) if CONFIG_ROOT is not None else CONFIG_PATH



def compose_config(config_name: str, overrides: Sequence[str] = ()) -> DictConfig:
    """``configs/<config_name>.yaml`` composed with Hydra ``overrides`` (no Hydra run, no output folder).

    Composition reads the YAML on disk at call time.
    """
    from hydra import compose, initialize_config_dir

    with initialize_config_dir(config_dir=CONFIG_DIR, version_base="1.3"):
        return compose(config_name, overrides=list(overrides))
