"""Checkpoint → bundle, shared by ``siamtrack-export`` and the demo."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from siamtrack.data.synthetic import PairConfig, render_pair
from siamtrack.engine.checkpoint import load_checkpoint
from siamtrack.engine.provenance import package_versions
from siamtrack.engine.tasks import task_head_type
from siamtrack.export.model_io import network_from_checkpoint
from siamtrack.export.onnx_export import DEFAULT_OPSET, ExportSpec, export_bundle
from siamtrack.export.parity import ParityReport
from siamtrack.export.quantize import QuantizeConfig, quantize_bundle
from siamtrack.plugins import load_plugins
from siamtrack.runtime.bundle import MAX_SIDE, BundleError, BundleMeta, sha256_file


def _crop_side(value: Any, key: str) -> int:
    """A crop side from a stored (untrusted) config: an integer in ``[1, MAX_SIDE]``, before anything of that
    size is rendered or traced (else :class:`BundleError` naming the key)."""
    if type(value) is not int or not 1 <= value <= MAX_SIDE:
        raise BundleError(f"{key}={value!r} must be an integer in [1, {MAX_SIDE}] (a crop side in pixels)")
    return value


def spec_from_config(config: dict[str, Any], search_size: int | None = None,
                     tracker_overrides: dict[str, Any] | None = None, opset: int = DEFAULT_OPSET,
                     tolerance: float = 1e-4) -> ExportSpec:
    """Export settings from a training run's resolved config.

    The head type (which names the graphs, :mod:`~siamtrack.export.signatures`) is that of the task
    class ``model.task._target_`` names, matched exactly against the task classes defined
    (:func:`~siamtrack.engine.tasks.task_head_type`: siamtrack's and loaded plugins'), never imported.

    Raises:
        BundleError: for a crop side that is not an integer in ``[1, MAX_SIDE]``, or a task whose head
            type is not known.
        ValueError: for a tracker override the config's ``model.tracker`` does not have.
    """
    model_cfg, data_cfg = config["model"], config["data"]
    task = model_cfg.get("task") if isinstance(model_cfg.get("task"), dict) else {}
    head_type = task_head_type(task.get("_target_"))
    if head_type is None:
        raise BundleError(f"model.task._target_={task.get('_target_')!r} is no task class siamtrack knows (its own, "
                          "or one of a plugin named in plugins=[...]), so the head type of the bundle is unknown")
    unknown = set(tracker_overrides or {}) - set(model_cfg["tracker"])
    if unknown:
        raise ValueError(f"unknown tracker option(s) {sorted(unknown)}; valid: {sorted(model_cfg['tracker'])}")
    return ExportSpec(
        family=model_cfg["family"],
        head_type=head_type,
        exemplar_size=_crop_side(data_cfg["exemplar_size"], "data.exemplar_size"),
        search_size=_crop_side(search_size or data_cfg["search_size"], "search_size" if search_size
                               else "data.search_size"),
        context=float(data_cfg.get("context", 0.5)),
        input=dict(model_cfg["input"]),
        tracker={**model_cfg["tracker"], **(tracker_overrides or {})},
        opset=opset,
        tolerance=tolerance,
    )


def relative_to_bundle(path: str | Path, bundle_dir: str | Path) -> str:
    """``path`` relative to the bundle folder, POSIX separators: ``bundle.json`` names no machine's folders."""
    return Path(os.path.relpath(Path(path).resolve(), Path(bundle_dir).resolve())).as_posix()


def training_provenance(checkpoint: str | Path, data: dict[str, Any], bundle_dir: str | Path) -> dict[str, Any]:
    """What ``bundle.json``'s ``source`` records about the run a checkpoint comes from.

    The checkpoint's path (relative to the bundle folder) and hash, its step, the run's seed, family, the
    pretrained weights its backbone started from (source and sha256), training
    data config, the whole resolved config, the command line that started it
    (when ``siamtrack-train`` did), the source commit it trained with
    (``+dirty``: uncommitted changes), its wall seconds in the step loop and the
    plugins its network needed; then what exported it (``exported_with``:
    :func:`~siamtrack.engine.provenance.package_versions` of this process).
    All plain data copied from the (weights-only loaded) checkpoint; nothing in
    it is ever executed.

    Args:
        checkpoint: The checkpoint file (its path and hash are recorded).
        data: Its payload, as ``load_checkpoint(checkpoint)`` returned it.
        bundle_dir: The bundle folder the path is made relative to.
    """
    config = data["config"]
    return {"checkpoint": relative_to_bundle(checkpoint, bundle_dir), "checkpoint_sha256": sha256_file(checkpoint),
            "step": int(data["step"]), "seed": config.get("seed"), "family": config["model"]["family"],
            "commit": data.get("versions", {}).get("siamtrack_commit", "unknown"),
            "command": data.get("command"), "train_seconds": round(float(data.get("train_seconds", 0.0)), 1),
            "pretrained": data.get("pretrained", {}), "plugins": data.get("plugins", []), "data": config.get("data"),
            "config": config, "exported_with": package_versions()}


def synthetic_pair(spec: ExportSpec, seed: int = 12345) -> tuple[np.ndarray, np.ndarray]:
    """A real rendered pair as model inputs ``([1,3,Z,Z], [1,3,S,S])`` float32 (raw 0..255 BGR)."""
    pair = render_pair(seed, 0, PairConfig(exemplar_size=spec.exemplar_size, search_size=spec.search_size,
                                           context=spec.context))
    to_nchw = lambda img: img.transpose(2, 0, 1)[None].astype(np.float32)  # noqa: E731
    return to_nchw(pair["exemplar"]), to_nchw(pair["search"])


def export_checkpoint(checkpoint: str | Path, output: str | Path, search_size: int | None = None,
                      tracker_overrides: dict[str, Any] | None = None, opset: int = DEFAULT_OPSET,
                      tolerance: float = 1e-4, quantize: str | None = None,
                      quantize_config: QuantizeConfig | None = None,
                      plugins: Sequence[str] = ()) -> tuple[BundleMeta, ParityReport]:
    """Load a checkpoint, export its network as a bundle and check parity.

    The checkpoint is untrusted: its network is rebuilt through the registry
    (:func:`~siamtrack.export.model_io.load_network`), and one that records plugins
    is refused unless ``plugins`` (or an earlier :func:`~siamtrack.plugins.load_plugins`
    of this process, as every app's ``plugins=`` does) names them. A run trained with
    ``trainer.ema`` exports its weight average; ``bundle.json``'s
    ``source.weights`` names the checkpoint entry exported (``model``,
    ``model_ema``, ``generator_ema``, ...). ``output`` changes only if
    every check passes (tracker settings, parity, int8 agreement); a bundle
    already there survives a failed export unchanged.

    Args:
        quantize: ``None``/``"fp32"`` keeps the fp32 graphs; ``"int8"`` then
            rewrites them with static QDQ quantization
            (:func:`siamtrack.export.quantize.quantize_bundle`), after the fp32
            parity check passed.
        quantize_config: Calibration settings for ``quantize="int8"``.
        plugins: Plugin modules to import first (:func:`siamtrack.plugins.load_plugins`), e.g. the
            package whose backbone the run trained.

    Returns:
        ``(the bundle's typed bundle.json, fp32 parity report)``.

    Raises:
        siamtrack.plugins.PluginError: for a plugin the checkpoint needs that was not named (nothing written).
    """
    if quantize not in (None, "fp32", "int8"):
        raise ValueError(f"quantize must be null, 'fp32' or 'int8', got {quantize!r}")
    load_plugins(plugins)
    data = load_checkpoint(checkpoint)
    model, config, weights = network_from_checkpoint(data, f"checkpoint {checkpoint}")
    spec = spec_from_config(config, search_size, tracker_overrides, opset, tolerance)
    source = {**training_provenance(checkpoint, data, output), "weights": weights}
    # Quantization runs on the staged fp32 bundle, so a failed int8 check publishes nothing either.
    finish = (lambda folder: quantize_bundle(folder, folder, quantize_config)) if quantize == "int8" else None
    return export_bundle(model, spec, output, real_pair=synthetic_pair(spec), source=source, finish=finish)
