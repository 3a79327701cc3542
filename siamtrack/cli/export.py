"""``siamtrack-export``: checkpoint → ONNX bundle (template + search graphs + bundle.json); or bundle → a copy
with new tracker settings (:mod:`siamtrack.export.retune`).

Re-tuning reads and writes bundles only, so it runs in the torch-free install
(``pip install siamtrack``); torch, onnx and the networks are imported only on
the checkpoint path, which names the ``train`` extra when it is missing.
"""

from __future__ import annotations

import logging
import sys
from pathlib import Path
from typing import Callable, TypeVar

from omegaconf import DictConfig, OmegaConf

from siamtrack.cli._hydra import require_train_extra, run_hydra
from siamtrack.export.retune import retune_bundle
from siamtrack.runtime.bundle import BundleError

log = logging.getLogger(__name__)
T = TypeVar("T")

#: Errors reported as one ``error: ...`` message (exit code 1) instead of a traceback; the
#: output folder is unchanged whenever one of them is raised. The checkpoint path adds its own
#: (:func:`_checkpoint_errors`).
REPORTED_ERRORS = (BundleError, ValueError, KeyError, FileNotFoundError)


USAGE = ("usage: siamtrack-export checkpoint=<runs/.../step_XXXXXXXX.pt> output=exported/<name>\n"
         "       siamtrack-export bundle=exported/<name> output=exported/<name> +tracker.<key>=<value> ...")


def _checkpoint_errors() -> tuple[type[Exception], ...]:
    """:data:`REPORTED_ERRORS` and the checkpoint path's own (their modules import torch)."""
    from siamtrack.engine.checkpoint import CheckpointError
    from siamtrack.export.parity import ParityError
    from siamtrack.export.quantize import QuantizationError
    from siamtrack.models.registry import UnsafeConfigError

    return (*REPORTED_ERRORS, CheckpointError, UnsafeConfigError, ParityError, QuantizationError)


def _or_exit(output: str, call: Callable[[], T], errors: tuple[type[Exception], ...] = REPORTED_ERRORS) -> T:
    """``call()``; one of ``errors`` ends the app as an ``error:`` line (``output`` is unchanged)."""
    try:
        return call()
    except errors as exc:
        text = exc.args[0] if isinstance(exc, KeyError) and exc.args else exc
        sys.exit(f"error: {text}\nnothing was written to {Path(output)}")


def _retune(cfg: DictConfig, overrides: dict) -> None:
    """``bundle=``: the bundle with new tracker settings (:func:`~siamtrack.export.retune.retune_bundle`)."""
    if cfg.checkpoint:
        raise SystemExit(f"error: give checkpoint= or bundle=, not both\n{USAGE}")
    meta = _or_exit(cfg.output, lambda: retune_bundle(cfg.bundle, cfg.output, overrides,
                                                            bool(cfg.get("tracker_allow_new", False))))
    log.info(f"wrote bundle {Path(cfg.output).resolve()} (graphs of {cfg.bundle}, tracker "
             f"{meta.source['retuned']['overrides']})")


def _export(cfg: DictConfig) -> None:
    overrides = OmegaConf.to_container(cfg.tracker, resolve=True) if cfg.tracker else {}
    if cfg.get("bundle"):
        _retune(cfg, overrides)
        return
    if not cfg.checkpoint:
        raise SystemExit(USAGE)
    require_train_extra("siamtrack-export checkpoint=...")
    from siamtrack.export.bundle_from_checkpoint import export_checkpoint
    from siamtrack.export.quantize import QuantizeConfig

    quant = OmegaConf.to_container(cfg.quantize_options, resolve=True) if cfg.quantize_options else {}
    meta, report = _or_exit(cfg.output, lambda: export_checkpoint(
        cfg.checkpoint, cfg.output, search_size=cfg.search_size, tracker_overrides=overrides, opset=cfg.opset,
        tolerance=cfg.tolerance, quantize=cfg.quantize, quantize_config=QuantizeConfig(**quant)),
        _checkpoint_errors())
    log.info(report)
    if meta.precision == "int8":
        agree = meta.quantization["fp32_agreement"]
        log.info(f"int8 (QDQ, per-channel weights, {meta.quantization['calibration_pairs']} calibration pairs): "
                 f"response correlation with fp32 {agree['correlation_mean']:.4f} (min "
                 f"{agree['correlation_min']:.4f}), peak {agree['peak_distance_cells_mean']:.2f} cells apart on "
                 f"{agree['pairs']} held-out pairs")
    side = meta.geometry.response_size
    log.info(f"wrote bundle {Path(cfg.output).resolve()} ({meta.family}, response {side}x{side})")


def main() -> None:
    """Console entry point (``siamtrack-export``)."""
    run_hydra(_export, "export")


if __name__ == "__main__":
    main()
