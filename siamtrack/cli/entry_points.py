"""Console entry points of the apps that need the ``train`` extra (torch, onnx, tensorboard).

A torch-free install (``pip install siamtrack``) still carries these scripts;
run there, they name the extra to install instead of failing on ``import
torch``. Each app's module is imported only after that check.
``siamtrack-export`` is not among them: re-tuning a bundle needs no torch, and
its checkpoint path checks for the extra itself (:mod:`siamtrack.cli.export`).
"""

from __future__ import annotations

import importlib

from siamtrack.cli._hydra import require_train_extra


def _run(module: str, prog: str) -> None:
    require_train_extra(prog)
    importlib.import_module(module).main()


def train() -> None:
    """``siamtrack-train`` (:mod:`siamtrack.cli.train`)."""
    _run("siamtrack.cli.train", "siamtrack-train")


def import_weights() -> None:
    """``siamtrack-import`` (:mod:`siamtrack.cli.import_weights`)."""
    _run("siamtrack.cli.import_weights", "siamtrack-import")


def bench() -> None:
    """``siamtrack-bench`` (:mod:`siamtrack.cli.bench`)."""
    _run("siamtrack.cli.bench", "siamtrack-bench")
