"""Write a bundle: ``template.onnx``, ``search.onnx`` and ``bundle.json``.

The model is split into two pure graphs with no state on the network:
``template_branch(z) -> kernel`` (run once at init) and
``search_branch(x, kernel) -> response`` (run every frame, with a dynamic
batch axis so all scales go in one call). The wrappers live here, not in the
model code; how the graphs' inputs and outputs are named follows from the
run's head type (:mod:`siamtrack.export.signatures`).
"""

from __future__ import annotations

import json
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np
import onnx
import torch
from torch import nn

import siamtrack
from siamtrack.export.parity import ParityReport, as_tuple, check_parity, check_tolerance
from siamtrack.export.signatures import GraphSignature, signature_for
from siamtrack.export.staging import staged_bundle
from siamtrack.export.torch_backend import torch_tracker
from siamtrack.runtime.bundle import FORMAT_VERSION, BundleError, BundleMeta, FileEntry, sha256_file

DEFAULT_OPSET = 17


class _TemplateGraph(nn.Module):
    def __init__(self, model: nn.Module):
        super().__init__()
        self.model = model

    def forward(self, exemplar: torch.Tensor):
        return self.model.template_branch(exemplar)


class _SearchGraph(nn.Module):
    def __init__(self, model: nn.Module):
        super().__init__()
        self.model = model

    def forward(self, search: torch.Tensor, *template_outputs: torch.Tensor):
        return self.model.search_branch(search, *template_outputs)


@dataclass
class ExportSpec:
    """Everything about the export that is not the weights.

    Attributes:
        family: Model family recorded in the bundle.
        head_type: The run's head type (its task's ``head_type``: ``score_map``, ``rpn``), which picks the
            graphs' signature (:func:`~siamtrack.export.signatures.signature_for`).
        exemplar_size: Exemplar crop side ``Z``.
        search_size: Search crop side ``S`` at tracking time.
        context: Context factor of the crops.
        input: Normalisation block (layout, colour order, range, mean, std).
        tracker: Tracker hyper-parameters.
        opset: ONNX opset.
        tolerance: Parity tolerance, relative to the torch output's max magnitude.
    """

    family: str
    head_type: str
    exemplar_size: int = 127
    search_size: int = 255
    context: float = 0.5
    input: dict[str, Any] = field(default_factory=dict)
    tracker: dict[str, Any] = field(default_factory=dict)
    opset: int = DEFAULT_OPSET
    tolerance: float = 1e-4


def _tensor_spec(name: str, shape: list, dtype: str = "float32") -> dict[str, Any]:
    return {"name": name, "shape": shape, "dtype": dtype}


def graph_metadata(meta: BundleMeta, graph: str) -> dict[str, str]:
    """The ONNX ``metadata_props`` of graph ``graph`` (``"template"``/``"search"``): what a tool that reads
    only the ``.onnx`` file (Netron, ``InferenceSession.get_modelmeta()``) needs to feed it.

    Keys are prefixed ``siamtrack.``; structured values are JSON (``input``: layout, colour order,
    value range, mean and std; ``geometry``: crop sides, stride, response side, context).
    """
    return {"siamtrack.format_version": str(meta.format_version), "siamtrack.family": meta.family,
            "siamtrack.graph": graph, "siamtrack.version": str(meta.siamtrack_version),
            "siamtrack.input": json.dumps(meta.input.to_dict(), sort_keys=True),
            "siamtrack.geometry": json.dumps(meta.geometry.to_dict(), sort_keys=True),
            "siamtrack.head": meta.head.type}


def _export_graph(module: nn.Module, args: tuple, path: Path, input_names: list[str], output_names: list[str],
                  dynamic_axes: dict, opset: int, metadata: dict[str, str]) -> None:
    # The TorchScript exporter handles the dynamic batch axis of these small conv graphs
    # directly; its deprecation warning is not actionable for users.
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        torch.onnx.export(module, args, str(path), input_names=input_names, output_names=output_names,
                          dynamic_axes=dynamic_axes, opset_version=opset, dynamo=False, do_constant_folding=True)
    graph = onnx.load(str(path))
    onnx.helper.set_model_props(graph, metadata)
    onnx.checker.check_model(graph, full_check=True)
    onnx.save(graph, str(path))


def build_meta(model: nn.Module, spec: ExportSpec, sig: GraphSignature) -> dict[str, Any]:
    """The ``bundle.json`` content, minus file hashes (shapes found by running the model once).

    :func:`check_runtime_meta` turns it into the typed :class:`~siamtrack.runtime.bundle.BundleMeta`.
    """
    z = torch.zeros(1, 3, spec.exemplar_size, spec.exemplar_size)
    x = torch.zeros(1, 3, spec.search_size, spec.search_size)
    with torch.no_grad():
        kernels = as_tuple(model.template_branch(z))
        maps = as_tuple(model.search_branch(x, *kernels))
    if len(kernels) != len(sig.template_outputs) or len(maps) != len(sig.search_outputs):
        raise ValueError(f"{spec.family}: the model returns {len(kernels)} template / {len(maps)} search outputs, "
                         f"the signature names {sig.template_outputs} / {sig.search_outputs}")
    kernel_specs = [_tensor_spec(n, list(k.shape)) for n, k in zip(sig.template_outputs, kernels)]
    r = model.response_size(spec.exemplar_size, spec.search_size)
    return {
        "format_version": FORMAT_VERSION,
        "family": spec.family,
        "siamtrack_version": siamtrack.__version__,
        "opset": spec.opset,
        "precision": "fp32",
        "files": {},
        "graphs": {
            "template": {
                "inputs": [_tensor_spec("exemplar", [1, 3, spec.exemplar_size, spec.exemplar_size])],
                "outputs": kernel_specs,
            },
            "search": {
                "inputs": [_tensor_spec("search", ["N", 3, spec.search_size, spec.search_size]), *kernel_specs],
                "outputs": [_tensor_spec(n, ["N", *m.shape[1:]]) for n, m in zip(sig.search_outputs, maps)],
            },
        },
        "input": dict(spec.input),
        "geometry": {"exemplar_size": spec.exemplar_size, "search_size": spec.search_size,
                     "total_stride": model.total_stride, "response_size": r, "context": spec.context},
        "head": dict(sig.head),
        "tracker": dict(spec.tracker),
        **sig.extra,
    }


def check_runtime_meta(model: nn.Module, meta: dict[str, Any]) -> BundleMeta:
    """Validate ``meta`` as the runtime validates a bundle at load, and build its tracker (on the torch model).

    The runtime's own code decides (:meth:`BundleMeta.from_dict
    <siamtrack.runtime.bundle.BundleMeta.from_dict>` and the tracker of the
    head type), nothing is copied; only the file hashes, which do not exist
    yet, are left out.

    Returns:
        The typed metadata (``files`` still empty).

    Raises:
        siamtrack.runtime.BundleError: for a value the runtime would refuse at
            load, e.g. ``tracker.window_influence=2`` (named), or a head type it has no tracker for.
    """
    try:
        typed = BundleMeta.from_dict(meta, require_files=False)
        torch_tracker(model, typed)
    except BundleError as exc:
        raise BundleError(f"the runtime would refuse this bundle ({exc}); fix the tracker setting (e.g. the "
                          "+tracker.* override) and export again") from exc
    return typed


def export_bundle(model: nn.Module, spec: ExportSpec, output: str | Path,
                  real_pair: tuple[np.ndarray, np.ndarray] | None = None,
                  source: dict[str, Any] | None = None,
                  finish: Callable[[Path], BundleMeta] | None = None) -> tuple[BundleMeta, ParityReport]:
    """Export ``model`` as a bundle folder and verify it against PyTorch.

    Nothing is written before the bundle's tracker settings pass the runtime's
    own checks (:func:`check_runtime_meta`); the graphs are then written and
    checked in a temporary sibling folder that replaces the bundle files of
    ``output`` only after every check passed (:func:`~siamtrack.export.staging.staged_bundle`),
    so a failed export leaves a bundle already in ``output`` as it was.

    Args:
        model: Network with ``template_branch``, ``search_branch``,
            ``response_size`` and ``total_stride``.
        spec: Family, sizes, normalisation, tracker settings, opset, tolerance.
        output: Bundle folder (created; its bundle files are replaced on success).
        real_pair: Optional ``(exemplar [1,3,Z,Z], search [1,3,S,S])`` float32
            inputs from real data, checked besides random inputs.
        source: Optional provenance recorded as the bundle's ``source`` (the
            checkpoint path and hash; ``siamtrack-bench runtime checkpoint=...``
            compares a given checkpoint with the recorded hash).
        finish: Optional further step on the checked bundle in the staging
            folder, e.g. int8 quantization: ``finish(folder) -> its new
            metadata``; it must pass too before anything is published.

    Returns:
        ``(metadata written to bundle.json, parity report)``; ``meta.to_dict()`` is the file's content.

    Raises:
        BundleError: for tracker settings the runtime would refuse (nothing written).
        ParityError: if onnxruntime and PyTorch disagree beyond ``spec.tolerance``
            or either side returns a non-finite value (nothing written).
        Exception: whatever ``finish`` raises (nothing written).
    """
    check_tolerance(spec.tolerance)  # before anything is traced or written
    model = model.eval().to("cpu", memory_format=torch.contiguous_format)
    sig = signature_for(model, spec)
    meta = check_runtime_meta(model, build_meta(model, spec, sig))
    with staged_bundle(output) as stage:
        meta, report = _write_checked(model, spec, sig, meta, stage, real_pair, source)
        if finish is not None:
            meta = finish(stage)
    return meta, report


def _write_checked(model: nn.Module, spec: ExportSpec, sig: GraphSignature, meta: BundleMeta, out: Path,
                   real_pair: tuple[np.ndarray, np.ndarray] | None,
                   source: dict[str, Any] | None) -> tuple[BundleMeta, ParityReport]:
    """Graphs, parity check and ``bundle.json`` (last) into the staging folder ``out``.

    Returns:
        ``(meta with the files and source recorded, parity report)``.
    """
    z = torch.zeros(1, 3, spec.exemplar_size, spec.exemplar_size)
    x = torch.zeros(3, 3, spec.search_size, spec.search_size)
    with torch.no_grad():
        kernels = as_tuple(model.template_branch(z))
    _export_graph(_TemplateGraph(model), (z,), out / "template.onnx", ["exemplar"], sig.template_outputs, {},
                  spec.opset, graph_metadata(meta, "template"))
    dynamic = {name: {0: "N"} for name in ["search", *sig.search_outputs]}
    _export_graph(_SearchGraph(model), (x, *kernels), out / "search.onnx", ["search", *sig.template_outputs],
                  sig.search_outputs, dynamic, spec.opset, graph_metadata(meta, "search"))
    report = check_parity(model, out, meta, spec.tolerance, real_pair)
    files = {name: FileEntry(f"{name}.onnx", sha256_file(out / f"{name}.onnx")) for name in ("template", "search")}
    meta = meta.replace(files=files, source=dict(source)) if source else meta.replace(files=files)
    meta.write(out)
    return meta, report
