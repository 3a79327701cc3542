"""onnxruntime-vs-PyTorch parity check run after every export."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import onnxruntime as ort
import torch
from torch import nn

from siamtrack.runtime.bundle import BundleMeta


class ParityError(RuntimeError):
    """Exported graphs disagree with the PyTorch model beyond the tolerance."""


@dataclass
class ParityCase:
    """One comparison: the largest absolute and scale-relative differences."""

    name: str
    max_abs: float
    max_rel: float


@dataclass
class ParityReport:
    """All comparisons of one export."""

    tolerance: float
    cases: list[ParityCase] = field(default_factory=list)

    @property
    def worst_rel(self) -> float:
        return max((c.max_rel for c in self.cases), default=0.0)

    def __str__(self) -> str:
        lines = [f"parity vs PyTorch (tolerance {self.tolerance:.0e} relative to the output's max |value|):"]
        lines += [f"  {c.name:<36} max abs {c.max_abs:.3e}  max rel {c.max_rel:.3e}" for c in self.cases]
        return "\n".join(lines)


def as_tuple(out) -> tuple[torch.Tensor, ...]:
    """A branch's output(s) as a tuple (single-output branches return a bare tensor)."""
    return out if isinstance(out, tuple) else (out,)


def _compare(name: str, ref: np.ndarray, got: np.ndarray) -> ParityCase:
    if ref.shape != got.shape:
        raise ParityError(f"{name}: onnxruntime output shape {got.shape} != PyTorch {ref.shape}")
    # NaN compared with a tolerance is never "greater": a non-finite output must fail on its own.
    for side, values in (("PyTorch", ref), ("onnxruntime", got)):
        if not np.all(np.isfinite(values)):
            count = int(np.size(values) - np.count_nonzero(np.isfinite(values)))
            raise ParityError(f"export failed the parity check: {side} output '{name}' holds {count} non-finite "
                              f"value(s) of {np.size(values)}; the network's weights or inputs are broken "
                              "(a NaN checkpoint?), nothing was exported")
    diff = float(np.abs(ref - got).max())
    scale = max(float(np.abs(ref).max()), 1e-12)
    return ParityCase(name, diff, diff / scale)


def check_tolerance(tolerance: Any) -> float:
    """``tolerance`` as a float if it is a finite number >= 0, else :class:`ParityError` naming it.

    ``nan`` would pass every comparison (``diff > nan`` is false) and ``inf`` or a
    negative bound means no check or none that can pass, so they are refused.
    """
    if isinstance(tolerance, bool) or not isinstance(tolerance, (int, float)) or not math.isfinite(tolerance) \
            or tolerance < 0:
        raise ParityError(f"tolerance={tolerance!r} must be a finite number >= 0 (the parity bound relative to "
                          "the output's max |value|, default 1e-4); nothing was exported")
    return float(tolerance)


def check_parity(model: nn.Module, bundle_dir: str | Path, meta: BundleMeta, tolerance: float = 1e-4,
                 real_pair: tuple[np.ndarray, np.ndarray] | None = None, seed: int = 0) -> ParityReport:
    """Compare onnxruntime and PyTorch on random inputs and on a real pair, for N = 1 and 3.

    Random inputs are uniform over the bundle's input range (two draws). The
    real pair, when given, is checked with N = 1 and, padded with two random
    crops, N = 3.

    Raises:
        ParityError: when any relative difference exceeds ``tolerance``, or
            any output of either side (template or search graph) is NaN/inf,
            naming that output; for a ``tolerance`` that is not a finite number >= 0.
    """
    tolerance = check_tolerance(tolerance)
    bundle_dir = Path(bundle_dir)
    tpl = ort.InferenceSession(str(bundle_dir / "template.onnx"), providers=["CPUExecutionProvider"])
    sea = ort.InferenceSession(str(bundle_dir / "search.onnx"), providers=["CPUExecutionProvider"])
    z_size, s_size = meta.geometry.exemplar_size, meta.geometry.search_size
    lo, hi = meta.input.value_range
    rng = np.random.default_rng(seed)

    def rand(n: int, size: int) -> np.ndarray:
        return rng.uniform(lo, hi, (n, 3, size, size)).astype(np.float32)

    inputs = [("random#1", rand(1, z_size), rand(3, s_size)), ("random#2", rand(1, z_size), rand(3, s_size))]
    if real_pair is not None:
        z, x = (np.ascontiguousarray(a, dtype=np.float32) for a in real_pair)
        inputs.append(("synthetic pair", z, np.concatenate([x, rand(2, s_size)])))
    template_names = meta.graphs.template.output_names()
    search_names = meta.graphs.search.output_names()
    report = ParityReport(tolerance)
    model = model.eval()
    for name, z, x in inputs:
        with torch.no_grad():
            kernels_ref = as_tuple(model.template_branch(torch.from_numpy(z)))
        kernels = tpl.run(template_names, {"exemplar": z})
        for out_name, ref, got in zip(template_names, kernels_ref, kernels):
            report.cases.append(_compare(f"{name} template {out_name}", ref.numpy(), got))
        for n in (1, 3):
            with torch.no_grad():
                refs = as_tuple(model.search_branch(torch.from_numpy(x[:n]), *kernels_ref))
            gots = sea.run(search_names, {"search": x[:n], **dict(zip(template_names, kernels))})
            for out_name, ref, got in zip(search_names, refs, gots):
                report.cases.append(_compare(f"{name} search {out_name} N={n}", ref.numpy(), got))
    if report.worst_rel > tolerance:
        raise ParityError(f"export failed the parity check:\n{report}")
    return report
