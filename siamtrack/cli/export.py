"""``siamtrack-export``: checkpoint → ONNX bundle (template + search graphs + bundle.json)."""

from __future__ import annotations

from pathlib import Path

from omegaconf import DictConfig, OmegaConf

from siamtrack.cli._hydra import run_hydra
from siamtrack.export.bundle_from_checkpoint import export_checkpoint


def _export(cfg: DictConfig) -> None:
    if not cfg.checkpoint:
        raise SystemExit("usage: siamtrack-export checkpoint=<runs/.../step_XXXXXXXX.pt> output=exported/<name>")
    overrides = OmegaConf.to_container(cfg.tracker, resolve=True) if cfg.tracker else {}
    meta, report = export_checkpoint(cfg.checkpoint, cfg.output, search_size=cfg.search_size,
                                     tracker_overrides=overrides, opset=cfg.opset, tolerance=cfg.tolerance)
    print(report)
    print(f"wrote bundle {Path(cfg.output).resolve()} ({meta['family']}, response "
          f"{meta['geometry']['response_size']}x{meta['geometry']['response_size']})")


def main() -> None:
    """Console entry point (``siamtrack-export``)."""
    run_hydra(_export, "export")


if __name__ == "__main__":
    main()
