"""The onnxruntime backend (``backend="onnxruntime"``, the runtime's default): ``template.onnx`` and ``search.onnx``."""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np
import onnxruntime as ort

from siamtrack.runtime.bundle import BUNDLE_FILE, BundleError, BundleMeta, check_session_shapes

__all__ = ["BACKEND", "OrtBackend"]


class OrtBackend:
    """:class:`~siamtrack.runtime.backends.Backend` on onnxruntime, reading ``template.onnx`` and ``search.onnx``.

    The search graph is fed by name: the crop input (``graphs.search.inputs[0]``)
    plus every template output whose name is also a search input, so bundles
    with several template outputs (e.g. SiamRPN's cls and loc kernels) need no
    code change.

    Args:
        bundle_dir: Bundle folder.
        meta: Verified metadata from :func:`~siamtrack.runtime.bundle.load_bundle_meta`.
        providers: onnxruntime execution providers; default ``["CPUExecutionProvider"]``.
        threads: ``intra_op_num_threads`` of the search session; ``None`` lets
            onnxruntime choose (all cores). The template session always runs on
            the calling thread (see ``__init__``).

    Raises:
        BundleError: if onnxruntime cannot load a graph (a custom operator, a
            corrupt file: one line naming it), the graphs' input names or fixed
            shapes do not match the metadata or a search input can be fed from
            neither the crops nor the template outputs.
    """

    def __init__(self, bundle_dir: str | Path, meta: BundleMeta, providers: Sequence[str] | None = None,
                 threads: int | None = None) -> None:
        bundle_dir = Path(bundle_dir)
        options = ort.SessionOptions()
        if threads is not None:
            if int(threads) < 1:
                raise ValueError(f"threads must be >= 1 or None, got {threads}")
            options.intra_op_num_threads = int(threads)
        providers = list(providers) if providers else ["CPUExecutionProvider"]
        # The template graph runs on the calling thread: it is small (one exemplar), and a second intra-op
        # pool would spin beside the search session's and take its cores whenever both run every frame
        # (tracker.template_rate > 0: 24 -> 15 ms per frame for the shipped bundle on 2 cores).
        template_options = ort.SessionOptions()
        template_options.intra_op_num_threads = 1
        self._template = self._session(bundle_dir, meta, "template", template_options, providers)
        self._search = self._session(bundle_dir, meta, "search", options, providers)
        # The graphs must be the ones bundle.json describes (geometry was checked against those shapes).
        for graph, session in (("template", self._template), ("search", self._search)):
            check_session_shapes(meta, graph, [(i.name, i.shape) for i in session.get_inputs()],
                                 [(o.name, o.shape) for o in session.get_outputs()], str(bundle_dir / BUNDLE_FILE))

        self.exemplar_name: str = meta.graphs.template.inputs[0].name
        self.crop_name: str = meta.graphs.search.inputs[0].name
        self.template_output_names = [o.name for o in self._template.get_outputs()]
        self.search_output_names = [o.name for o in self._search.get_outputs()]
        template_inputs = [i.name for i in self._template.get_inputs()]
        search_inputs = [i.name for i in self._search.get_inputs()]
        if template_inputs != [self.exemplar_name]:
            raise BundleError(f"template graph inputs {template_inputs} != [{self.exemplar_name!r}] "
                              "named in bundle.json")
        if self.crop_name not in search_inputs:
            raise BundleError(f"search graph has no input {self.crop_name!r} (its inputs: {search_inputs})")
        # Check the wiring once here rather than failing on the first frame.
        self._fed_from_template = [n for n in search_inputs if n != self.crop_name]
        unfed = [n for n in self._fed_from_template if n not in self.template_output_names]
        if unfed:
            raise BundleError(f"search graph inputs {unfed} are not template outputs "
                              f"(template outputs: {self.template_output_names})")

    @staticmethod
    def _session(bundle_dir: Path, meta: BundleMeta, graph: str, options: ort.SessionOptions,
                 providers: list[str]) -> ort.InferenceSession:
        path = bundle_dir / meta.files[graph].path
        try:
            return ort.InferenceSession(str(path), sess_options=options, providers=providers)
        except Exception as exc:  # onnxruntime's pybind errors (Fail, InvalidGraph, NoSuchFile, ...) share no base
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise BundleError(f"onnxruntime cannot load {path} (files.{graph} of {bundle_dir / BUNDLE_FILE}): "
                              f"{type(exc).__name__}: {first[:300]}; re-export the bundle, or check the "
                              f"providers {providers}") from exc

    def template(self, exemplar: np.ndarray) -> dict[str, np.ndarray]:
        """See :meth:`siamtrack.runtime.backends.Backend.template`."""
        exemplar = np.ascontiguousarray(exemplar, dtype=np.float32)
        outputs = self._template.run(None, {self.exemplar_name: exemplar})
        return dict(zip(self.template_output_names, outputs))

    def search(self, crops: np.ndarray, template_outputs: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """See :meth:`siamtrack.runtime.backends.Backend.search`."""
        feed = {self.crop_name: np.ascontiguousarray(crops, dtype=np.float32)}
        for name in self._fed_from_template:
            feed[name] = template_outputs[name]
        outputs = self._search.run(None, feed)
        return dict(zip(self.search_output_names, outputs))


#: What ``create_backend("onnxruntime", ...)`` builds.
BACKEND = OrtBackend
