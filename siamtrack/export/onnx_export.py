"""Write a bundle: ``template.onnx``, ``search.onnx`` and ``bundle.json``.

The model is split into two pure graphs with no state on the network:
``template_branch(z) -> kernel`` (run once at init) and
``search_branch(x, kernel) -> response`` (run every frame, with a dynamic
batch axis so all scales go in one call). The wrappers live here, not in the
model code.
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
class GraphSignature:
    """How a family's two branches are named in the bundle.

    Attributes:
        template_outputs: Names of ``template_branch``'s outputs, in order; the
            search graph takes them as inputs after the crops.
        search_outputs: Names of ``search_branch``'s outputs, in order.
        head: The bundle's ``head`` block, which picks the runtime tracker.
        extra: Further top-level bundle keys (e.g. anchors).
    """

    template_outputs: list[str]
    search_outputs: list[str]
    head: dict[str, Any]
    extra: dict[str, Any] = field(default_factory=dict)


#: family -> function(model, spec) -> GraphSignature. Families register here, not in the runtime.
SIGNATURES: dict[str, Callable[[nn.Module, "ExportSpec"], GraphSignature]] = {}


def register_signature(*families: str):
    """Decorator registering a signature function for ``families``."""
    def wrap(fn):
        for family in families:
            SIGNATURES[family] = fn
        return fn
    return wrap


@register_signature("siamfc", "siamfc_mobilenetv2")
def score_map_signature(model: nn.Module, spec: "ExportSpec") -> GraphSignature:
    """SiamFC-style bundles: one kernel in, one ``[N, 1, R, R]`` response out."""
    return GraphSignature(["kernel"], ["response"], {"type": "score_map", "response_output": "response"})


# ALTO exports only its generator, a SiamFC-family net: same graphs, same runtime tracker.
register_signature("alto")(score_map_signature)


@register_signature("siamrpn", "siamrpnpp_mobilenetv2", "siamrpnpp_r50")
def rpn_signature(model: nn.Module, spec: "ExportSpec") -> GraphSignature:
    """SiamRPN bundles: ``cls_kernel``/``loc_kernel`` in (``cls_kernel_<l>``/``loc_kernel_<l>`` per level of a
    multi-level head), ``cls [N, 2k, R, R]`` and ``loc [N, 4k, R, R]`` out, and the anchor set (order of
    :mod:`siamtrack.targets.anchors`) as the ``anchors`` block."""
    r = model.response_size(spec.exemplar_size, spec.search_size)
    levels = len(getattr(model.head, "levels", [model.head]))
    kernels = ["cls_kernel", "loc_kernel"] if levels == 1 else \
        [f"{kind}_kernel_{level}" for level in range(levels) for kind in ("cls", "loc")]
    return GraphSignature(kernels, ["cls", "loc"],
                          {"type": "rpn", "cls_output": "cls", "loc_output": "loc"},
                          extra={"anchors": model.anchors.to_meta(r)})


# SiamResNet22 is SiamFC on another backbone: the same one-kernel, one-response graphs.
register_signature("siamresnet22")(score_map_signature)


@register_signature("ensemble")
def ensemble_signature(model: nn.Module, spec: "ExportSpec") -> GraphSignature:
    """SN−DN ensemble: two kernels in; the combined response (eq. 3.7) plus both nets' logits out.

    The runtime tracks on ``response`` like any score-map bundle; the raw maps are for analysis.
    """
    return GraphSignature(
        ["kernel_sn", "kernel_dn"], ["response", "response_sn", "response_dn"],
        {"type": "score_map", "response_output": "response", "combine": "tanh(sn / 2) - tanh(dn / 2)",
         "range": [-2.0, 2.0], "extra_outputs": ["response_sn", "response_dn"]})


@register_signature("fusion")
def fusion_signature(model: nn.Module, spec: "ExportSpec") -> GraphSignature:
    """Coarse-fine fusion: shallow and deep kernels in; the fused map plus both raw maps out.

    ``response`` lies on the shallow (stride-4) grid, which is what ``geometry.total_stride``
    and ``geometry.response_size`` describe; the deep map is resampled onto it inside the graph.
    """
    r_shallow, r_deep = model.map_sizes(spec.exemplar_size, spec.search_size)
    return GraphSignature(
        ["kernel_shallow", "kernel_deep"], ["response", "response_shallow", "response_deep"],
        {"type": "score_map", "response_output": "response", "extra_outputs": ["response_shallow", "response_deep"],
         "fusion_weights": {"shallow": model.weights[0], "deep": model.weights[1]},
         "maps": {"response_shallow": {"stride": model.shallow_stride, "size": r_shallow},
                  "response_deep": {"stride": model.deep_stride, "size": r_deep}}})


def signature_for(model: nn.Module, spec: "ExportSpec") -> GraphSignature:
    """The registered signature of ``spec.family``."""
    if spec.family not in SIGNATURES:
        raise KeyError(f"no export signature for family {spec.family!r}; known: {sorted(SIGNATURES)}")
    return SIGNATURES[spec.family](model, spec)


@dataclass
class ExportSpec:
    """Everything about the export that is not the weights.

    Attributes:
        family: Model family recorded in the bundle.
        exemplar_size: Exemplar crop side ``Z``.
        search_size: Search crop side ``S`` at tracking time.
        context: Context factor of the crops.
        input: Normalisation block (layout, colour order, range, mean, std).
        tracker: Tracker hyper-parameters.
        opset: ONNX opset.
        tolerance: Parity tolerance, relative to the torch output's max magnitude.
    """

    family: str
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
