"""``siamtrack-import``: a peer's trained weights (siamfc-pytorch, pysot) → ONNX bundle."""

from __future__ import annotations

import logging
import sys
from pathlib import Path

from omegaconf import DictConfig, OmegaConf

from siamtrack.cli._hydra import run_hydra
from siamtrack.export.importers import IMPORTERS, WeightImportError, import_weights
from siamtrack.export.parity import ParityError
from siamtrack.runtime.bundle import BundleError

log = logging.getLogger(__name__)

USAGE = ("usage: siamtrack-import source=siamfc-pytorch checkpoint=<state_dict.pth> output=exported/<name>\n"
         "       siamtrack-import source=pysot config=<experiments/.../config.yaml> checkpoint=<model.pth> "
         "output=exported/<name>")


def _import(cfg: DictConfig) -> None:
    if not cfg.source or not cfg.checkpoint:
        raise SystemExit(f"{USAGE}\n(sources: {', '.join(sorted(IMPORTERS))})")
    overrides = OmegaConf.to_container(cfg.tracker, resolve=True) if cfg.tracker else {}
    options = {"out_scale": cfg.out_scale} if cfg.out_scale is not None else {}
    try:
        meta, report = import_weights(cfg.source, cfg.checkpoint, cfg.output, config=cfg.config,
                                      search_size=cfg.search_size, tracker_overrides=overrides, opset=cfg.opset,
                                      tolerance=cfg.tolerance, **options)
    except (WeightImportError, ParityError, BundleError) as err:  # the export publishes nothing on failure
        sys.exit(f"error: {err}\nnothing was written to {Path(cfg.output)}")
    log.info(report)
    geo, spec = meta.geometry, meta.input
    log.info(f"wrote bundle {Path(cfg.output).resolve()} ({cfg.source} -> {meta.family}, "
             f"{spec.colour_order} {spec.range[0]}-{spec.range[1]}, "
             f"search {geo.search_size}, response {geo.response_size}x{geo.response_size})")


def main() -> None:
    """Console entry point (``siamtrack-import``)."""
    run_hydra(_import, "import")


if __name__ == "__main__":
    main()
