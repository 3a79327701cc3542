"""Static int8 quantization of an exported bundle (onnxruntime, QDQ format).

``siamtrack-export ... quantize=int8`` exports the fp32 bundle, checks its
parity against PyTorch as usual, then rewrites both graphs with
QuantizeLinear/DequantizeLinear pairs:

* activations ``uint8`` (asymmetric), weights ``int8`` per output channel,
  ranges calibrated (min/max) on crops of pairs from the synthetic generator
  (the exemplar graph on exemplar crops, the search graph on search crops and
  the kernels the fp32 template graph makes from the matching exemplars);
* graph inputs and outputs stay float32, so the runtime runs an int8 bundle
  exactly like an fp32 one; ``bundle.json`` records ``"precision": "int8"``
  and a ``"quantization"`` block (settings, calibration, and how closely the
  int8 responses follow the fp32 ones on held-out pairs).

Quantization changes the numbers, so the fp32 parity tolerance cannot apply.
What is checked instead, on held-out generator pairs, is what tracking needs:
the int8 response correlates with the fp32 one (Pearson ``r``) and puts its
peak at the same place (mean peak distance in response cells). Export fails
when the correlation drops below ``min_correlation``.
"""

from __future__ import annotations

import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

import numpy as np
import onnx
import onnxruntime as ort
from onnxruntime.quantization import CalibrationDataReader, QuantFormat, QuantType, quantize_static
from onnxruntime.quantization.shape_inference import quant_pre_process

from siamtrack.data.synthetic import PairConfig, render_pair
from siamtrack.runtime.bundle import BUNDLE_FILE, BundleMeta, FileEntry, load_bundle_meta, sha256_file
from siamtrack.runtime.preprocess import InputTransform

__all__ = ["QuantizeConfig", "QuantizationError", "quantize_bundle", "calibration_pairs"]


class QuantizationError(RuntimeError):
    """The int8 graphs disagree too much with the fp32 ones to be trusted."""


@dataclass(frozen=True)
class QuantizeConfig:
    """Settings of :func:`quantize_bundle`.

    Attributes:
        calibration_pairs: Generator pairs used to calibrate activation ranges.
        check_pairs: Held-out pairs (other indices) for the int8-vs-fp32 check.
        seed: Generator stream of the calibration and check pairs.
        shift: Target offset from the search-crop centre (crop pixels): wider
            than training's so the ranges cover what tracking sees.
        per_channel: One weight scale per output channel (else per tensor).
        reduce_range: 7-bit weights, for CPUs whose int8 dot product saturates
            (pre-VNNI x86); off by default, the check below catches trouble.
        min_correlation: Export fails if the mean Pearson correlation between
            int8 and fp32 responses on the check pairs is below this.
    """

    calibration_pairs: int = 64
    check_pairs: int = 16
    seed: int = 4242
    shift: float = 48.0
    per_channel: bool = True
    reduce_range: bool = False
    min_correlation: float = 0.98


def calibration_pairs(meta: BundleMeta, count: int, seed: int, shift: float, start: int = 0) -> Iterator[tuple[np.ndarray, np.ndarray]]:
    """Yield ``count`` generator pairs as graph inputs ``([1,3,Z,Z], [1,3,S,S])`` float32.

    Pixels go through the runtime's own :class:`~siamtrack.runtime.preprocess.InputTransform`.
    """
    geometry = meta.geometry
    cfg = PairConfig(exemplar_size=int(geometry.exemplar_size), search_size=int(geometry.search_size),
                     context=float(geometry.context), shift=shift, negative_prob=0.0)
    transform = InputTransform(meta.input)

    def to_input(image: np.ndarray) -> np.ndarray:
        return transform(image)[None]

    for i in range(start, start + count):
        pair = render_pair(seed, i, cfg)
        yield to_input(pair["exemplar"]), to_input(pair["search"])


class _FeedReader(CalibrationDataReader):
    """Hands onnxruntime's calibrator a fixed list of input feeds."""

    def __init__(self, feeds: list[dict[str, np.ndarray]]):
        self._feeds = iter(feeds)

    def get_next(self) -> dict[str, np.ndarray] | None:
        return next(self._feeds, None)


def _session(path: Path) -> ort.InferenceSession:
    opts = ort.SessionOptions()
    opts.log_severity_level = 3
    return ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])


def _feeds(meta: BundleMeta, template: ort.InferenceSession, pairs) -> tuple[list[dict], list[dict]]:
    """Template and search graph feeds for ``pairs`` (kernels from the fp32 template graph)."""
    names = [o.name for o in template.get_outputs()]
    t_feeds, s_feeds = [], []
    for z, x in pairs:
        kernels = template.run(None, {"exemplar": z})
        t_feeds.append({"exemplar": z})
        s_feeds.append({"search": x, **dict(zip(names, kernels))})
    return t_feeds, s_feeds


def _quantize_graph(src: Path, dst: Path, feeds: list[dict], cfg: QuantizeConfig, work: Path) -> None:
    pre = work / f"{src.stem}_pre.onnx"
    # Shape inference + graph optimisation first, as onnxruntime's quantization guide asks.
    quant_pre_process(str(src), str(pre), skip_symbolic_shape=True)
    quantize_static(str(pre), str(dst), _FeedReader(feeds), quant_format=QuantFormat.QDQ,
                    activation_type=QuantType.QUInt8, weight_type=QuantType.QInt8,
                    per_channel=cfg.per_channel, reduce_range=cfg.reduce_range)
    # Quantization keeps only its own metadata_props; put back the fp32 graph's (input convention etc.).
    quantized = onnx.load(str(dst))
    props = {p.key: p.value for p in quantized.metadata_props}
    props.update({p.key: p.value for p in onnx.load(str(src)).metadata_props})
    onnx.helper.set_model_props(quantized, props)
    onnx.save(quantized, str(dst))


def _agreement(fp32: Path, int8: Path, s_feeds_fp32: list[dict], t_feeds: list[dict],
               main_output: str) -> dict[str, float]:
    """Correlation and peak distance of the int8 bundle's main response vs fp32, run end to end."""
    s32 = _session(fp32 / "search.onnx")  # its kernel inputs (s_feeds_fp32) came from the fp32 template
    t8, s8 = _session(int8 / "template.onnx"), _session(int8 / "search.onnx")
    names = [o.name for o in t8.get_outputs()]
    corr, dist, rel = [], [], []
    for tf, sf in zip(t_feeds, s_feeds_fp32):
        ref = s32.run([main_output], sf)[0]
        kernels8 = dict(zip(names, t8.run(None, tf)))
        out = s8.run([main_output], {"search": sf["search"], **kernels8})[0]
        a, b = ref.reshape(-1).astype(np.float64), out.reshape(-1).astype(np.float64)
        corr.append(float(np.corrcoef(a, b)[0, 1]) if a.std() > 0 and b.std() > 0 else float(np.allclose(a, b)))
        rel.append(float(np.abs(a - b).max() / max(np.abs(a).max(), 1e-12)))
        # Peak of the first channel map (score maps: the response; RPN: foreground logits).
        pa = np.unravel_index(np.argmax(ref[0, -1] if ref.ndim == 4 else ref[0]), ref.shape[-2:])
        pb = np.unravel_index(np.argmax(out[0, -1] if out.ndim == 4 else out[0]), out.shape[-2:])
        dist.append(float(np.hypot(pa[0] - pb[0], pa[1] - pb[1])))
    return {"correlation_mean": float(np.mean(corr)), "correlation_min": float(np.min(corr)),
            "peak_distance_cells_mean": float(np.mean(dist)), "max_rel_diff_mean": float(np.mean(rel)),
            "pairs": len(corr)}


def quantize_bundle(bundle: str | Path, output: str | Path, cfg: QuantizeConfig | None = None) -> BundleMeta:
    """Write an int8 copy of the fp32 bundle ``bundle`` into ``output``.

    Args:
        bundle: An fp32 bundle folder (``bundle.json`` + graphs).
        output: Destination folder (may equal ``bundle``: the graphs are replaced).
        cfg: Calibration and checking settings.

    Returns:
        The new bundle's metadata (``.to_dict()`` is its ``bundle.json``).

    Raises:
        QuantizationError: when the int8 responses correlate with the fp32
            ones less than ``cfg.min_correlation`` (nothing is written then).
        ValueError: when ``bundle`` is not an fp32 bundle.
    """
    cfg = cfg or QuantizeConfig()
    src, out = Path(bundle), Path(output)
    meta = load_bundle_meta(src)
    if meta.precision_label != "fp32":
        raise ValueError(f"{src}: can only quantize an fp32 bundle, this one is {meta.precision!r}")
    main_output = meta.graphs.search.outputs[0].name
    with tempfile.TemporaryDirectory(prefix="siamtrack_quant_") as tmp:
        work = Path(tmp)
        fp32 = work / "fp32"
        fp32.mkdir()
        for name in ("template", "search"):
            shutil.copy(src / meta.files[name].path, fp32 / f"{name}.onnx")
        template = _session(fp32 / "template.onnx")
        t_cal, s_cal = _feeds(meta, template, calibration_pairs(meta, cfg.calibration_pairs, cfg.seed, cfg.shift))
        t_chk, s_chk = _feeds(meta, template, calibration_pairs(meta, cfg.check_pairs, cfg.seed, cfg.shift,
                                                                start=cfg.calibration_pairs))
        int8 = work / "int8"
        int8.mkdir()
        _quantize_graph(fp32 / "template.onnx", int8 / "template.onnx", t_cal, cfg, work)
        _quantize_graph(fp32 / "search.onnx", int8 / "search.onnx", s_cal, cfg, work)
        agreement = _agreement(fp32, int8, s_chk, t_chk, main_output)
        if agreement["correlation_mean"] < cfg.min_correlation:
            raise QuantizationError(
                f"int8 responses follow fp32 with mean correlation {agreement['correlation_mean']:.4f} "
                f"< {cfg.min_correlation} on {agreement['pairs']} held-out pairs; nothing written. Try "
                f"quantize_reduce_range=true, more calibration pairs, or keep the fp32 bundle")
        out.mkdir(parents=True, exist_ok=True)
        (out / BUNDLE_FILE).unlink(missing_ok=True)  # never leave metadata pointing at unchecked graphs
        for name in ("template", "search"):
            shutil.copy(int8 / f"{name}.onnx", out / f"{name}.onnx")
    new_meta = meta.replace(
        precision="int8",
        files={name: FileEntry(f"{name}.onnx", sha256_file(out / f"{name}.onnx")) for name in ("template", "search")},
        quantization={
            "format": "QDQ", "activations": "uint8", "weights": "int8",
            "per_channel": cfg.per_channel, "reduce_range": cfg.reduce_range, "calibration": "minmax",
            "calibration_pairs": cfg.calibration_pairs, "seed": cfg.seed, "shift": cfg.shift,
            "fp32_agreement": agreement,
        })
    new_meta.write(out)
    return new_meta
