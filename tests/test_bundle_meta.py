"""The typed bundle contract (``BundleMeta``): exact round trip to bundle.json, typed views, validated once.

The strict per-key validation (types, ranges, versions, hashes, graph shapes)
is tested where it always was: ``tests/test_runtime_bundle.py`` and section 5
of ``tests/test_trust.py``; bundles exported by every family are round-tripped
by the export tests (``test_export``, ``test_e2e_scoremap``, ``test_siamrpn``,
``test_quantize``, ``test_import_weights``).
"""

from __future__ import annotations

import copy
import json

import numpy as np
import pytest

from siamtrack.runtime import BundleError, BundleMeta, load_bundle_meta, tracker_factory
from siamtrack.runtime.bundle import HEAD_PARAMS, FileEntry
from siamtrack.runtime.siamfc import ScoreMapParams
from siamtrack.runtime.siamrpn import RPNParams
from test_runtime_bundle import TOY_META, make_toy_bundle


def _tensor(name, shape):
    return {"name": name, "shape": shape, "dtype": "float32"}


def _score_map(head: dict, outputs: list[str], **top) -> dict:
    meta = copy.deepcopy(TOY_META)
    meta["files"]["template"]["sha256"] = "0" * 64
    meta["files"]["search"]["sha256"] = "1" * 64
    meta["head"] = head
    meta["graphs"]["search"]["outputs"] = [_tensor(n, ["N", 1, 17, 17]) for n in outputs]
    meta.update(top)
    return meta


def _rpn() -> dict:
    k, r = 1, 17
    kernels = [_tensor("cls_kernel", [1, 2 * 8, 4, 4]), _tensor("loc_kernel", [1, 4 * 8, 4, 4])]
    return {
        "format_version": 1, "family": "siamrpn", "siamtrack_version": "0.1.0", "opset": 17, "precision": "fp32",
        "files": {"template": {"path": "template.onnx", "sha256": "2" * 64},
                  "search": {"path": "search.onnx", "sha256": "3" * 64}},
        "graphs": {"template": {"inputs": [_tensor("exemplar", [1, 3, 127, 127])], "outputs": kernels},
                   "search": {"inputs": [_tensor("search", ["N", 3, 255, 255]), *kernels],
                              "outputs": [_tensor("cls", ["N", 2 * k, r, r]), _tensor("loc", ["N", 4 * k, r, r])]}},
        "input": {"layout": "NCHW", "colour_order": "BGR", "range": [0, 255], "mean": [0.0, 0.0, 0.0],
                  "std": [1.0, 1.0, 1.0]},
        "geometry": {"exemplar_size": 127, "search_size": 255, "total_stride": 8, "response_size": r, "context": 0.5},
        "head": {"type": "rpn", "cls_output": "cls", "loc_output": "loc"},
        "tracker": {"penalty_k": 0.04, "window_influence": 0.44, "lr": 0.4, "min_size": 10.0, "top_k": 0,
                    "nms_iou": 0.5},
        "anchors": {"stride": 8, "ratios": [1.0], "scales": [8.0], "rounding": "float", "num_anchors": k,
                    "score_size": r, "order": "a * R * R + y * R + x",
                    "boxes": [[8.0 * (x - 8), 8.0 * (y - 8), 64.0, 64.0] for y in range(r) for x in range(r)]},
        "source": {"checkpoint": "/runs/a/step_00000004.pt", "checkpoint_sha256": "4" * 64},
    }


BUNDLES = {
    # as the exporter writes them (key order included)
    "siamfc": _score_map({"type": "score_map", "response_output": "response"}, ["response"]),
    "ensemble": _score_map({"type": "score_map", "response_output": "response",
                            "combine": "tanh(sn / 2) - tanh(dn / 2)", "range": [-2.0, 2.0],
                            "extra_outputs": ["response_sn", "response_dn"]},
                           ["response", "response_sn", "response_dn"]),
    "fusion": _score_map({"type": "score_map", "response_output": "response",
                          "extra_outputs": ["response_shallow", "response_deep"],
                          "fusion_weights": {"shallow": 0.5, "deep": 0.5},
                          "maps": {"response_shallow": {"stride": 4, "size": 33},
                                   "response_deep": {"stride": 8, "size": 17}}},
                         ["response", "response_shallow", "response_deep"]),
    "siamrpn": _rpn(),
    "int8 imported": _score_map({"type": "score_map", "response_output": "response"}, ["response"],
                                precision="int8",
                                source={"importer": "siamfc-pytorch", "path": "/w/a.pth", "sha256": "5" * 64,
                                        "config": None, "options": {"out_scale": 0.001}},
                                quantization={"format": "QDQ", "fp32_agreement": {"correlation_mean": 0.99}}),
}


@pytest.mark.parametrize("name", BUNDLES)
def test_round_trip_is_exact_down_to_the_json_text(name):
    raw = BUNDLES[name]
    meta = BundleMeta.from_dict(raw)
    assert meta.to_dict() == raw
    assert json.dumps(meta.to_dict(), indent=2) == json.dumps(raw, indent=2)  # values keep their JSON types
    assert BundleMeta.from_dict(meta.to_dict()) == meta
    assert meta.to_dict() is not meta.to_dict()  # a fresh dict each time, nothing shared


def test_keys_this_runtime_does_not_read_are_carried_along():
    raw = copy.deepcopy(BUNDLES["siamfc"])
    raw["calibration_note"] = {"by": "hand"}
    raw["geometry"]["note"] = "measured"
    raw["files"]["template"]["bytes"] = 1234
    raw["graphs"]["search"]["outputs"][0]["doc"] = "logits"
    raw["input"]["gamma"] = 1.0
    raw["tracker"]["future_setting"] = 3
    raw.pop("siamtrack_version")
    raw["graphs"]["template"]["inputs"][0].pop("dtype")
    assert BundleMeta.from_dict(raw).to_dict() == raw


def test_typed_views():
    meta = BundleMeta.from_dict(BUNDLES["ensemble"])
    assert meta.family == "siamfc" and meta.format_version == 1 and meta.precision_label == "fp32"
    assert meta.head.type == "score_map" and meta.head.options["combine"].startswith("tanh")
    assert meta.geometry.response_size == 17 and meta.geometry.context == 0.5
    assert meta.graphs.search.output_names() == ["response", "response_sn", "response_dn"]
    assert meta.graphs.search.inputs[0].shape == ("N", 3, 255, 255)
    assert meta.files["search"] == FileEntry("search.onnx", "1" * 64)
    assert meta.input.value_range == (0.0, 255.0) and not meta.input.rgb
    assert isinstance(meta.params, ScoreMapParams) and meta.params.scale_num == 3
    assert type(meta.params.window_influence) is float and meta.params.subpixel is False
    rpn = BundleMeta.from_dict(BUNDLES["siamrpn"])
    assert isinstance(rpn.params, RPNParams) and rpn.params.anchors.shape == (289, 4)
    assert not rpn.params.anchors.flags.writeable  # shared by every tracker of the bundle
    assert rpn.source["checkpoint_sha256"] == "4" * 64
    assert BundleMeta.from_dict(BUNDLES["int8 imported"]).precision_label == "int8"


def test_blocks_are_read_only_copies():
    raw = copy.deepcopy(BUNDLES["siamfc"])
    meta = BundleMeta.from_dict(raw)
    raw["tracker"]["window_influence"] = 0.9
    assert meta.tracker["window_influence"] == 0.176
    with pytest.raises(TypeError):
        meta.tracker["window_influence"] = 0.9  # type: ignore[index]
    with pytest.raises(AttributeError):
        meta.family = "other"  # type: ignore[misc]


def test_replace_changes_only_what_an_export_records():
    meta = BundleMeta.from_dict(BUNDLES["siamfc"])
    files = {"template": FileEntry("template.onnx", "a" * 64), "search": FileEntry("search.onnx", "b" * 64)}
    new = meta.replace(precision="int8", files=files, quantization={"format": "QDQ"})
    assert new.precision == "int8" and new.files["template"].sha256 == "a" * 64 and new.quantization == {"format": "QDQ"}
    assert new.geometry == meta.geometry and new.params == meta.params and meta.precision == "fp32"
    with pytest.raises(TypeError, match=r"not \['tracker'\].*from_dict"):
        meta.replace(tracker={"window_influence": 2})


@pytest.mark.parametrize("edit, message", [
    (lambda m: m.update(precision=5), "precision must be a non-empty string"),
    (lambda m: m.update(source="runs/a"), "source must be an object"),
    (lambda m: m.update(opset=True), "opset must be an integer"),
    (lambda m: m.update(family=""), "family=\"\" must be a non-empty string"),
    (lambda m: m["head"].update(type=["score_map"]), "head.type=.* must be a non-empty string"),
    (lambda m: m["graphs"]["search"]["outputs"][0].pop("shape"), r"graphs\.search\.outputs\[0\]\.shape must be a list"),
    (lambda m: m["files"]["search"].update(sha256=7), r"files\.search\.sha256 must be a non-empty string"),
    (lambda m: m["input"].update(colour_order="HSV"), "colour_order must be 'BGR' or 'RGB'"),
    (lambda m: m.update(tracker=[1, 2]), "tracker must be a mapping"),
])
def test_malformed_blocks_are_refused_naming_the_key(edit, message):
    raw = copy.deepcopy(BUNDLES["siamfc"])
    edit(raw)
    with pytest.raises(BundleError, match=message):
        BundleMeta.from_dict(raw)


def test_only_the_exporter_may_leave_the_files_out():
    raw = copy.deepcopy(BUNDLES["siamfc"])
    raw["files"] = {}
    with pytest.raises(BundleError, match="'files.template'"):
        BundleMeta.from_dict(raw)
    assert BundleMeta.from_dict(raw, require_files=False).files == {}


def test_tracker_parameters_are_parsed_once_at_load(tmp_path, monkeypatch):
    calls = []
    parse = ScoreMapParams.from_meta

    def counting(meta, where="bundle.json"):
        calls.append(where)
        return parse(meta, where)

    monkeypatch.setitem(HEAD_PARAMS, "score_map", counting)
    monkeypatch.setattr(ScoreMapParams, "from_meta", staticmethod(counting))
    bundle = make_toy_bundle(tmp_path / "b")
    meta = load_bundle_meta(bundle)
    assert len(calls) == 1 and calls[0].endswith("bundle.json")
    make = tracker_factory(bundle, meta=meta, threads=1)
    trackers = [make() for _ in range(3)]
    assert len(calls) == 1 and all(t.params is meta.params for t in trackers)


def test_an_unknown_head_type_loads_but_gets_no_tracker(tmp_path):
    raw = json.loads((make_toy_bundle(tmp_path / "b") / "bundle.json").read_text())
    raw["head"]["type"] = "mystery"
    (tmp_path / "b" / "bundle.json").write_text(json.dumps(raw))
    meta = load_bundle_meta(tmp_path / "b")
    assert meta.params is None and meta.to_dict() == raw
    with pytest.raises(BundleError, match="no tracker for head.type 'mystery'"):
        tracker_factory(tmp_path / "b", meta=meta)


def test_input_defaults_apply_when_the_block_is_empty():
    raw = copy.deepcopy(BUNDLES["siamfc"])
    raw["input"] = {}
    meta = BundleMeta.from_dict(raw)
    assert meta.input.to_dict() == {} and meta.input.value_range == (0.0, 255.0)
    mean, std = meta.input.normalisation
    np.testing.assert_array_equal(mean, [0, 0, 0])
    np.testing.assert_array_equal(std, [1, 1, 1])
