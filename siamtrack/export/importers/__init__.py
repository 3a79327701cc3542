"""Peers' trained weights → siamtrack bundles, through the normal export and its parity check.

Each importer rebuilds a peer's published network from siamtrack's own
modules, copies the peer's tensors in under siamtrack's names (every key and
shape checked), and describes the source's conventions (colour order, input
range, crop sizes, context, tracker settings, anchors) as an
:class:`~siamtrack.export.onnx_export.ExportSpec`. :func:`import_weights` then
exports it like a trained checkpoint.

===================  ==========================================================
``siamfc-pytorch``   :mod:`siamtrack.export.importers.siamfc_pytorch`
``pysot``            :mod:`siamtrack.export.importers.pysot` (``siamrpn_alex_dwxcorr``; SiamRPN++
                     ``siamrpn_r50_l234_dwxcorr``, ``siamrpn_mobilev2_l234_dwxcorr`` via
                     :mod:`~siamtrack.export.importers.pysot_rpnpp`)
===================  ==========================================================
"""

from __future__ import annotations

import inspect
from pathlib import Path
from typing import Any, Callable

import numpy as np

from siamtrack.export.bundle_from_checkpoint import relative_to_bundle, synthetic_pair
from siamtrack.export.importers import pysot, siamfc_pytorch
from siamtrack.export.importers.base import ImportedModel
from siamtrack.export.importers.state_dict import WeightImportError
from siamtrack.export.onnx_export import DEFAULT_OPSET, export_bundle
from siamtrack.export.parity import ParityReport
from siamtrack.runtime.bundle import sha256_file

__all__ = ["IMPORTERS", "ImportedModel", "WeightImportError", "import_weights", "load_source"]

#: ``source=`` name → ``load(checkpoint, config=None, search_size=None, **options) -> ImportedModel``.
IMPORTERS: dict[str, Callable[..., ImportedModel]] = {siamfc_pytorch.NAME: siamfc_pytorch.load,
                                                      pysot.NAME: pysot.load}


def load_source(source: str, checkpoint: str | Path, config: str | Path | None = None,
                search_size: int | None = None, **options: Any) -> ImportedModel:
    """Rebuild a peer's network with its weights (no export).

    Raises:
        WeightImportError: for an unknown source, an option it does not take, or
            a checkpoint/config that does not fit (the file and key are named).
    """
    if source not in IMPORTERS:
        raise WeightImportError(f"unknown source {source!r}; siamtrack imports {sorted(IMPORTERS)}")
    load = IMPORTERS[source]
    known = set(inspect.signature(load).parameters) - {"checkpoint", "config", "search_size"}
    unknown = sorted(set(options) - known)
    if unknown:
        raise WeightImportError(f"source {source} takes no option(s) {unknown} (its options: {sorted(known)})")
    return load(checkpoint, config=config, search_size=search_size, **options)


def _real_pair(spec) -> tuple[np.ndarray, np.ndarray]:
    """A rendered pair in the source's colour order (the generator renders BGR)."""
    z, x = synthetic_pair(spec)
    if str(spec.input.get("colour_order", "BGR")).upper() == "RGB":
        z, x = np.ascontiguousarray(z[:, ::-1]), np.ascontiguousarray(x[:, ::-1])
    return z, x


def import_weights(source: str, checkpoint: str | Path, output: str | Path, config: str | Path | None = None,
                   search_size: int | None = None, tracker_overrides: dict[str, Any] | None = None,
                   opset: int = DEFAULT_OPSET, tolerance: float = 1e-4,
                   **options: Any) -> tuple[dict[str, Any], ParityReport]:
    """Import a peer's checkpoint and export it as a bundle (parity-checked like any export).

    Args:
        source: ``"siamfc-pytorch"`` or ``"pysot"``.
        checkpoint: The peer's ``.pth``.
        output: Bundle folder.
        config: The peer's config file (pysot's experiment YAML; none for siamfc-pytorch).
        search_size: Search crop side at tracking time (default: the source's).
        tracker_overrides: Replacements for the source's tracker settings (names must exist).
        opset: ONNX opset.
        tolerance: Parity tolerance relative to the output's max magnitude.
        **options: Importer options (siamfc-pytorch: ``out_scale``).

    Returns:
        ``(bundle.json content, parity report)``; ``meta["source"]`` records the
        importer, the checkpoint (and config) path and sha256, the options and
        the architecture built.

    Raises:
        WeightImportError: see :func:`load_source`; also for an unknown tracker override.
        ParityError: if onnxruntime and PyTorch disagree beyond ``tolerance``.
    """
    imported = load_source(source, checkpoint, config, search_size, **options)
    spec = imported.spec
    unknown = sorted(set(tracker_overrides or {}) - set(spec.tracker))
    if unknown:
        raise WeightImportError(f"unknown tracker option(s) {unknown} for source {source}; "
                                f"valid: {sorted(spec.tracker)}")
    spec.tracker.update(tracker_overrides or {})
    spec.opset, spec.tolerance = opset, tolerance

    def file_record(path: str | Path) -> dict[str, str]:
        return {"path": relative_to_bundle(path, output), "sha256": sha256_file(path)}

    # Not "checkpoint": that key names a siamtrack training checkpoint (siamtrack-bench reloads it).
    provenance = {"importer": source, **file_record(checkpoint),
                  "config": file_record(config) if config is not None else None,
                  "options": dict(imported.options), "architecture": dict(imported.architecture)}
    return export_bundle(imported.model, spec, output, real_pair=_real_pair(spec), source=provenance)
