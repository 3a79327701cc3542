"""Shared fixtures: composed configs and tiny trained models."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir

from siamtrack.configs import CONFIG_DIR

ROOT = Path(__file__).resolve().parents[1]
PYTHON = sys.executable


def compose_train(*overrides: str):
    """Compose ``configs/train.yaml`` with ``experiment=tiny`` plus overrides (no Hydra run)."""
    with initialize_config_dir(config_dir=CONFIG_DIR, version_base="1.3"):
        return compose("train", overrides=["experiment=tiny", "run_name=test", *overrides])


@pytest.fixture
def subprocess_env() -> dict[str, str]:
    """Environment for CLI subprocesses: quiet, single-threaded, repo on the path."""
    env = dict(os.environ)
    env.update(OMP_NUM_THREADS="1", PYTHONPATH=str(ROOT), HYDRA_FULL_ERROR="0")
    return env
