"""The ``"torch"`` runtime backend: the runtime's trackers on a PyTorch model (the parity reference for bundles).

The runtime never imports this module itself: the backend registry
(:mod:`siamtrack.runtime.backends`) names it as
``"siamtrack.export.torch_backend:TorchBackend"`` and imports it only when
``backend="torch"`` is asked for, e.g.
``load_tracker(bundle, backend="torch", checkpoint="step_100.pt")``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from torch import nn

from siamtrack.export.model_io import load_model
from siamtrack.export.parity import as_tuple
from siamtrack.runtime import BundleMeta, Tracker, create_backend, tracker_from_backend

__all__ = ["TorchBackend", "torch_tracker"]


class TorchBackend:
    """The runtime :class:`~siamtrack.runtime.backends.Backend` interface over a torch model.

    Args:
        bundle_dir: The bundle folder (unused: the graphs come from the model; ``None`` is fine).
        meta: Bundle metadata; its graph input/output names are used so both
            backends return identically keyed dicts.
        model: Network with ``template_branch`` and ``search_branch`` (eval mode is forced).
        checkpoint: Instead of ``model``: a training checkpoint, loaded through the safe
            loader (:func:`~siamtrack.export.model_io.load_model`: plain data, registered parts only).

    Raises:
        ValueError: unless exactly one of ``model`` and ``checkpoint`` is given.
    """

    def __init__(self, bundle_dir: str | Path | None, meta: BundleMeta, model: nn.Module | None = None,
                 checkpoint: str | Path | None = None) -> None:
        if (model is None) == (checkpoint is None):
            raise ValueError("the torch backend needs exactly one of model=<nn.Module> and checkpoint=<step_*.pt>")
        if model is None:
            model, _ = load_model(checkpoint)
        self.model = model.eval()
        self.template_outputs = meta.graphs.template.output_names()
        self.search_inputs = [t.name for t in meta.graphs.search.inputs][1:]
        self.search_outputs = meta.graphs.search.output_names()

    @torch.no_grad()
    def template(self, exemplar: np.ndarray) -> dict[str, np.ndarray]:
        outs = as_tuple(self.model.template_branch(torch.from_numpy(exemplar)))
        return {n: o.numpy() for n, o in zip(self.template_outputs, outs)}

    @torch.no_grad()
    def search(self, crops: np.ndarray, template_outputs: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        kernels = [torch.from_numpy(template_outputs[n]) for n in self.search_inputs]
        outs = as_tuple(self.model.search_branch(torch.from_numpy(crops), *kernels))
        return {n: o.numpy() for n, o in zip(self.search_outputs, outs)}


def torch_tracker(model: nn.Module, meta: BundleMeta) -> Tracker:
    """The same tracker the bundle gives, but running ``model`` (in memory, no bundle folder) in PyTorch."""
    return tracker_from_backend(create_backend("torch", None, meta, model=model), meta)
