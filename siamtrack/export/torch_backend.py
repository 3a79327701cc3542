"""Run the runtime's trackers on a PyTorch model (the parity reference for ONNX bundles)."""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from siamtrack.export.parity import as_tuple
from siamtrack.runtime import Tracker, tracker_from_backend


class TorchBackend:
    """The runtime :class:`~siamtrack.runtime.Backend` interface over a torch model.

    Args:
        model: Network with ``template_branch`` and ``search_branch`` (eval mode is forced).
        meta: Bundle metadata; its graph input/output names are used so both
            backends return identically keyed dicts.
    """

    def __init__(self, model: nn.Module, meta: dict):
        self.model = model.eval()
        self.template_outputs = [o["name"] for o in meta["graphs"]["template"]["outputs"]]
        self.search_inputs = [i["name"] for i in meta["graphs"]["search"]["inputs"]][1:]
        self.search_outputs = [o["name"] for o in meta["graphs"]["search"]["outputs"]]

    @torch.no_grad()
    def template(self, exemplar: np.ndarray) -> dict[str, np.ndarray]:
        outs = as_tuple(self.model.template_branch(torch.from_numpy(exemplar)))
        return {n: o.numpy() for n, o in zip(self.template_outputs, outs)}

    @torch.no_grad()
    def search(self, crops: np.ndarray, template_outputs: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        kernels = [torch.from_numpy(template_outputs[n]) for n in self.search_inputs]
        outs = as_tuple(self.model.search_branch(torch.from_numpy(crops), *kernels))
        return {n: o.numpy() for n, o in zip(self.search_outputs, outs)}


def torch_tracker(model: nn.Module, meta: dict) -> Tracker:
    """The same tracker the bundle gives, but running ``model`` in PyTorch."""
    return tracker_from_backend(TorchBackend(model, meta), meta)
