"""Export signatures: how a network's two graphs are named in a bundle, found from the task's head type.

A signature is ``fn(model, spec) -> GraphSignature``: the names of the template
graph's outputs (the search graph's inputs after the crops), of the search
graph's outputs, and the bundle's ``head`` block, which picks the runtime
tracker. The run's head type (:attr:`siamtrack.engine.tasks.Task.head_type`,
``spec.head_type``) chooses it, never the family's name, so a new family on an
existing head (a backbone of its own, say) needs none:

* ``score_map``: one kernel in, one ``[N, 1, R, R]`` response out;
* ``rpn``: cls and loc kernels in (per level of a multi-level head), cls and loc maps out, plus the anchors.

A network class whose graphs carry more than its head type's outputs (the
ensemble's and the fusion's raw maps) registers its own signature for that
head type (:func:`register_signature` with ``network=``; a subclass inherits
it); a new head type registers its default beside its runtime tracker.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Callable

from torch import nn

from siamtrack.models.ensemble import SiamEnsemble
from siamtrack.models.fusion import SiamFusion

if TYPE_CHECKING:
    from siamtrack.export.onnx_export import ExportSpec

__all__ = ["GraphSignature", "SIGNATURES", "Signature", "register_signature", "signature_for"]


@dataclass
class GraphSignature:
    """How a network's two branches are named in the bundle.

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


#: ``fn(model, spec) -> GraphSignature``.
Signature = Callable[[nn.Module, "ExportSpec"], GraphSignature]

#: ``(head type, network class or None for the head type's default)`` → signature.
SIGNATURES: dict[tuple[str, type | None], Signature] = {}


def register_signature(head_type: str, network: type | None = None) -> Callable[[Signature], Signature]:
    """Decorator: ``fn`` names the graphs of ``head_type`` bundles (of ``network`` and its subclasses when given).

    Args:
        head_type: A task's ``head_type`` (the bundle's ``head.type``).
        network: A network class whose graphs differ from the head type's default; ``None``: the default.
    """
    def wrap(fn: Signature) -> Signature:
        SIGNATURES[(head_type, network)] = fn
        return fn

    return wrap


def signature_for(model: nn.Module, spec: "ExportSpec") -> GraphSignature:
    """The signature of ``spec.head_type`` for ``model``: its class's own (nearest in its MRO), else the default.

    Raises:
        KeyError: for a head type with no signature, naming the known ones and how to add one.
    """
    for cls in type(model).__mro__:
        fn = SIGNATURES.get((spec.head_type, cls))
        if fn is not None:
            return fn(model, spec)
    fn = SIGNATURES.get((spec.head_type, None))
    if fn is None:
        known = sorted({head for head, _ in SIGNATURES})
        raise KeyError(f"no export signature for head type {spec.head_type!r} (family {spec.family!r}); known head "
                       f"types: {known}; a new one registers it with "
                       "siamtrack.export.signatures.register_signature(head_type)")
    return fn(model, spec)


@register_signature("score_map")
def score_map_signature(model: nn.Module, spec: "ExportSpec") -> GraphSignature:
    """Score-map bundles (SiamFC, SiamResNet22, ALTO's generator, any backbone): one kernel in, one
    ``[N, 1, R, R]`` response out."""
    return GraphSignature(["kernel"], ["response"], {"type": "score_map", "response_output": "response"})


@register_signature("rpn")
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


@register_signature("score_map", network=SiamEnsemble)
def ensemble_signature(model: nn.Module, spec: "ExportSpec") -> GraphSignature:
    """SN−DN ensemble: two kernels in; the combined response (eq. 3.7) plus both nets' logits out.

    The runtime tracks on ``response`` like any score-map bundle; the raw maps are for analysis.
    """
    return GraphSignature(
        ["kernel_sn", "kernel_dn"], ["response", "response_sn", "response_dn"],
        {"type": "score_map", "response_output": "response", "combine": "tanh(sn / 2) - tanh(dn / 2)",
         "range": [-2.0, 2.0], "extra_outputs": ["response_sn", "response_dn"]})


@register_signature("score_map", network=SiamFusion)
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
