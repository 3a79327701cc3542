"""int8 bundles: static QDQ quantization, recorded precision, agreement with fp32, clear failures."""

import json
import subprocess

import numpy as np
import onnx
import pytest
import torch
from omegaconf import OmegaConf

from conftest import PYTHON, ROOT, compose_train
from siamtrack.data.sequences import render_sequence
from siamtrack.export.bundle_from_checkpoint import spec_from_config, synthetic_pair
from siamtrack.export.onnx_export import export_bundle
from siamtrack.export.quantize import QuantizationError, QuantizeConfig, quantize_bundle
from siamtrack.geometry import iou_xywh
from siamtrack.models.backbones.alexnet import AlexNet
from siamtrack.models.heads import XCorr
from siamtrack.models.siamfc import SiamFC
from siamtrack.runtime import load_bundle_meta, load_tracker

FAST = QuantizeConfig(calibration_pairs=8, check_pairs=4)


@pytest.fixture(scope="module")
def fp32_bundle(tmp_path_factory):
    torch.manual_seed(0)
    model = SiamFC(AlexNet(width=0.25), XCorr()).eval()
    spec = spec_from_config(OmegaConf.to_container(compose_train(), resolve=True))
    out = tmp_path_factory.mktemp("fp32")
    export_bundle(model, spec, out, real_pair=synthetic_pair(spec))
    return out


@pytest.fixture(scope="module")
def int8_bundle(fp32_bundle, tmp_path_factory):
    out = tmp_path_factory.mktemp("int8")
    meta = quantize_bundle(fp32_bundle, out, FAST)
    return out, meta


def test_int8_bundle_records_precision_and_agreement(int8_bundle):
    out, meta = int8_bundle
    on_disk = load_bundle_meta(out)  # also verifies the new graphs' hashes
    assert on_disk.to_dict() == json.loads((out / "bundle.json").read_text()) == meta.to_dict()
    assert meta.precision == "int8"
    q = meta.quantization
    assert q["format"] == "QDQ" and q["per_channel"] and q["calibration_pairs"] == 8
    agree = q["fp32_agreement"]
    assert agree["pairs"] == 4 and agree["correlation_mean"] >= FAST.min_correlation
    assert 0.0 < agree["max_rel_diff_mean"] < 0.5  # quantized: close, but not bit-equal


def test_int8_graphs_hold_int8_weights_and_keep_float_io(int8_bundle, fp32_bundle):
    out, _ = int8_bundle
    for name in ("template", "search"):
        model = onnx.load(str(out / f"{name}.onnx"))
        ops = {n.op_type for n in model.graph.node}
        assert {"QuantizeLinear", "DequantizeLinear"} <= ops
        fp32_props = {p.key: p.value for p in onnx.load(str(fp32_bundle / f"{name}.onnx")).metadata_props}
        assert fp32_props.items() <= {p.key: p.value for p in model.metadata_props}.items()
        assert fp32_props["siamtrack.graph"] == name
        int8_weights = [t for t in model.graph.initializer if t.data_type == onnx.TensorProto.INT8]
        assert int8_weights, f"{name}: no int8 weights"
        # Per-channel: some weight scale is a vector (one per output channel).
        scales = [t for t in model.graph.initializer if t.name.endswith("_scale") and len(t.dims) == 1]
        assert scales, f"{name}: no per-channel scales"
        float_io = [v.type.tensor_type.elem_type for v in (*model.graph.input, *model.graph.output)]
        assert set(float_io) == {onnx.TensorProto.FLOAT}
        ref = onnx.load(str(fp32_bundle / f"{name}.onnx"))
        assert [i.name for i in model.graph.input] == [i.name for i in ref.graph.input]
        assert [o.name for o in model.graph.output] == [o.name for o in ref.graph.output]


def test_runtime_tracks_with_an_int8_bundle_like_fp32(int8_bundle, fp32_bundle):
    out, _ = int8_bundle
    seq = render_sequence(seed=3, index=2, length=12)
    trackers = [load_tracker(fp32_bundle, threads=1), load_tracker(out, threads=1)]
    for t in trackers:
        t.init(seq.frame(0), seq.boxes[0])
    overlaps = []
    for i in range(1, len(seq)):
        (b32, _), (b8, s8) = (t.update(seq.frame(i)) for t in trackers)
        assert np.isfinite(b8).all() and np.isfinite(s8)
        overlaps.append(float(iou_xywh(b32[None], b8[None])[0]))
    assert np.mean(overlaps) > 0.8, overlaps


def test_quantizing_twice_is_refused(int8_bundle, tmp_path):
    out, _ = int8_bundle
    with pytest.raises(ValueError, match="only quantize an fp32 bundle"):
        quantize_bundle(out, tmp_path / "again", FAST)


def test_poor_agreement_fails_and_writes_no_metadata(fp32_bundle, tmp_path):
    strict = QuantizeConfig(calibration_pairs=4, check_pairs=2, min_correlation=1.01)
    with pytest.raises(QuantizationError, match="correlation"):
        quantize_bundle(fp32_bundle, tmp_path / "bad", strict)
    assert not (tmp_path / "bad" / "bundle.json").exists()


def test_export_cli_quantizes(tmp_path, subprocess_env):
    def run(*args):
        proc = subprocess.run([PYTHON, "-m", *args], cwd=ROOT, env=subprocess_env, capture_output=True, text=True,
                              timeout=600)
        assert proc.returncode == 0, proc.stderr[-3000:]
        return proc

    run("siamtrack.cli.train", "experiment=tiny", "trainer.max_steps=2", f"hydra.run.dir={tmp_path}/run")
    ckpt = tmp_path / "run/checkpoints/step_00000002.pt"
    proc = run("siamtrack.cli.export", f"checkpoint={ckpt}", f"output={tmp_path}/b8", "quantize=int8",
               "quantize_options.calibration_pairs=4", "quantize_options.check_pairs=2")
    assert "int8 (QDQ" in proc.stdout
    meta = load_bundle_meta(tmp_path / "b8")
    assert meta.precision == "int8" and meta.source["checkpoint"] == "../run/checkpoints/step_00000002.pt"
