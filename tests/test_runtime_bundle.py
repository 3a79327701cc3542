"""Bundle verification tests, plus a toy bundle and clip other tests reuse.

``make_toy_bundle`` writes a real bundle (ONNX built with ``onnx.helper``, no
torch, no exporter): template = grey → 8×8 average pool → mean-subtracted
``[1, 1, 15, 15]`` kernel; search = grey → 8×8 average pool (255 → 31) →
correlation with the kernel → ``[N, 1, 17, 17]`` response. Its response peaks
where the exemplar's bright blob lies, so it tracks ``make_square_clip``.
"""

from __future__ import annotations

import copy
import hashlib
import json
from pathlib import Path

import numpy as np
import onnx
import pytest
from onnx import TensorProto, helper

from siamtrack.runtime.bundle import FORMAT_VERSION, BundleError, load_bundle_meta, sha256_file

TOY_META = {
    "format_version": 1,
    "family": "siamfc",
    "siamtrack_version": "0.1.0",
    "opset": 18,
    "precision": "fp32",
    "files": {"template": {"path": "template.onnx", "sha256": ""},
              "search": {"path": "search.onnx", "sha256": ""}},
    "graphs": {
        "template": {"inputs": [{"name": "exemplar", "shape": [1, 3, 127, 127], "dtype": "float32"}],
                     "outputs": [{"name": "kernel", "shape": [1, 1, 15, 15], "dtype": "float32"}]},
        "search": {"inputs": [{"name": "search", "shape": ["N", 3, 255, 255], "dtype": "float32"},
                              {"name": "kernel", "shape": [1, 1, 15, 15], "dtype": "float32"}],
                   "outputs": [{"name": "response", "shape": ["N", 1, 17, 17], "dtype": "float32"}]},
    },
    "input": {"layout": "NCHW", "colour_order": "BGR", "range": [0, 255],
              "mean": [0.0, 0.0, 0.0], "std": [1.0, 1.0, 1.0]},
    "geometry": {"exemplar_size": 127, "search_size": 255, "total_stride": 8, "response_size": 17,
                 "context": 0.5},
    "head": {"type": "score_map", "response_output": "response"},
    "tracker": {"scale_num": 3, "scale_step": 1.0375, "scale_penalty": 0.9745, "scale_lr": 0.59,
                "window_influence": 0.176, "response_up": 16, "min_scale": 0.2, "max_scale": 5.0},
}


def _grey_pool(prefix: str, source: str) -> list:
    """Nodes: channel mean (keepdims) then 8×8/8 average pool → ``{prefix}_pool``."""
    return [
        helper.make_node("ReduceMean", [source, "axes_c"], [f"{prefix}_grey"], keepdims=1),
        helper.make_node("AveragePool", [f"{prefix}_grey"], [f"{prefix}_pool"],
                         kernel_shape=[8, 8], strides=[8, 8]),
    ]


def _model(graph) -> onnx.ModelProto:
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 18)])
    model.ir_version = 10  # readable by any onnxruntime >= 1.17
    onnx.checker.check_model(model)
    return model


def toy_template_model() -> onnx.ModelProto:
    """exemplar ``[1, 3, 127, 127]`` → kernel ``[1, 1, 15, 15]`` (zero-mean pooled grey)."""
    axes_c = helper.make_tensor("axes_c", TensorProto.INT64, [1], [1])
    axes_hw = helper.make_tensor("axes_hw", TensorProto.INT64, [2], [2, 3])
    nodes = _grey_pool("z", "exemplar") + [
        helper.make_node("ReduceMean", ["z_pool", "axes_hw"], ["z_mean"], keepdims=1),
        helper.make_node("Sub", ["z_pool", "z_mean"], ["kernel"]),
    ]
    graph = helper.make_graph(
        nodes, "toy_template",
        [helper.make_tensor_value_info("exemplar", TensorProto.FLOAT, [1, 3, 127, 127])],
        [helper.make_tensor_value_info("kernel", TensorProto.FLOAT, [1, 1, 15, 15])],
        initializer=[axes_c, axes_hw])
    return _model(graph)


def toy_search_model() -> onnx.ModelProto:
    """search ``[N, 3, 255, 255]`` + kernel → response ``[N, 1, 17, 17]``."""
    axes_c = helper.make_tensor("axes_c", TensorProto.INT64, [1], [1])
    gain = helper.make_tensor("gain", TensorProto.FLOAT, [], [1.0 / 225.0])
    nodes = _grey_pool("x", "search") + [
        helper.make_node("Conv", ["x_pool", "kernel"], ["x_corr"]),
        helper.make_node("Mul", ["x_corr", "gain"], ["response"]),
    ]
    graph = helper.make_graph(
        nodes, "toy_search",
        [helper.make_tensor_value_info("search", TensorProto.FLOAT, ["N", 3, 255, 255]),
         helper.make_tensor_value_info("kernel", TensorProto.FLOAT, [1, 1, 15, 15])],
        [helper.make_tensor_value_info("response", TensorProto.FLOAT, ["N", 1, 17, 17])],
        initializer=[axes_c, gain])
    return _model(graph)


def make_toy_bundle(directory: str | Path, tracker: dict | None = None, **top_level) -> Path:
    """Write the toy bundle into ``directory`` (created) and return it.

    Args:
        directory: Bundle folder.
        tracker: Overrides merged into the ``tracker`` block.
        **top_level: Top-level keys replaced as given (e.g. ``format_version=2``).
    """
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    meta = copy.deepcopy(TOY_META)
    for graph, model in (("template", toy_template_model()), ("search", toy_search_model())):
        path = directory / meta["files"][graph]["path"]
        onnx.save(model, str(path))
        meta["files"][graph]["sha256"] = hashlib.sha256(path.read_bytes()).hexdigest()
    meta["tracker"].update(tracker or {})
    meta.update(top_level)
    (directory / "bundle.json").write_text(json.dumps(meta, indent=2))
    return directory


def make_square_clip(n: int = 20, size: tuple[int, int] = (240, 320), side: int = 30,
                     start: tuple[float, float] = (60.0, 80.0), step: tuple[float, float] = (5.0, 3.0),
                     background: int = 20, foreground: int = 230) -> tuple[list[np.ndarray], np.ndarray]:
    """A bright square moving on a dark background.

    Returns:
        ``(frames, boxes)``: ``n`` ``[H, W, 3]`` uint8 BGR frames and ``[n, 4]``
        ground-truth ``(x, y, w, h)`` (integer-aligned squares).
    """
    height, width = size
    frames, boxes = [], []
    for t in range(n):
        x, y = int(round(start[0] + step[0] * t)), int(round(start[1] + step[1] * t))
        frame = np.full((height, width, 3), background, np.uint8)
        frame[max(y, 0):max(y + side, 0), max(x, 0):max(x + side, 0)] = foreground
        frames.append(frame)
        boxes.append((x, y, side, side))
    return frames, np.asarray(boxes, dtype=np.float64)


def make_two_square_clip(n: int) -> tuple[list[np.ndarray], np.ndarray]:
    """Two bright squares far apart, moving in opposite directions (the toy bundle cannot tell them apart up close).

    Returns:
        ``(frames, boxes)``: ``n`` ``[240, 320, 3]`` uint8 frames and ``[n, 2, 4]`` ``(x, y, w, h)``.
    """
    frames, boxes = [], []
    for t in range(n):
        frame = np.full((240, 320, 3), 20, np.uint8)
        pair = [(40 + 5 * t, 40 + 3 * t, 30, 30), (230 - 3 * t, 150 + 2 * t, 30, 30)]
        for x, y, w, h in pair:
            frame[y:y + h, x:x + w] = 230
        frames.append(frame)
        boxes.append(pair)
    return frames, np.asarray(boxes, dtype=np.float64)


# ---------------------------------------------------------------------- tests
@pytest.fixture()
def bundle(tmp_path: Path) -> Path:
    return make_toy_bundle(tmp_path / "toy")


def test_valid_bundle_loads(bundle: Path) -> None:
    meta = load_bundle_meta(bundle)
    assert meta.head.type == "score_map"
    assert load_bundle_meta(bundle / "bundle.json").family == "siamfc"
    assert sha256_file(bundle / "search.onnx") == meta.files["search"].sha256


def test_modified_file_is_named(bundle: Path) -> None:
    with open(bundle / "search.onnx", "ab") as handle:
        handle.write(b"\0")
    with pytest.raises(BundleError, match=r"search\.onnx.*modified.*re-export"):
        load_bundle_meta(bundle)


def test_missing_file_is_named(bundle: Path) -> None:
    (bundle / "template.onnx").unlink()
    with pytest.raises(BundleError, match=r"template\.onnx.*missing.*re-export"):
        load_bundle_meta(bundle)


@pytest.mark.parametrize("version, message", [(FORMAT_VERSION + 1, "newer"), (0, "unknown"),
                                              ("1", "integer")])
def test_format_version_checked(tmp_path: Path, version, message: str) -> None:
    bundle = make_toy_bundle(tmp_path / "b", format_version=version)
    with pytest.raises(BundleError, match=message):
        load_bundle_meta(bundle)


@pytest.mark.parametrize("dotted", ["head", "head.type", "files.search.sha256", "graphs.search.inputs",
                                    "tracker", "format_version"])
def test_missing_key_is_named(bundle: Path, dotted: str) -> None:
    meta = json.loads((bundle / "bundle.json").read_text())
    node = meta
    *parents, leaf = dotted.split(".")
    for key in parents:
        node = node[key]
    del node[leaf]
    (bundle / "bundle.json").write_text(json.dumps(meta))
    with pytest.raises(BundleError, match=f"'{dotted}'"):
        load_bundle_meta(bundle)


def test_not_a_bundle(tmp_path: Path) -> None:
    with pytest.raises(BundleError, match="does not exist"):
        load_bundle_meta(tmp_path / "nope")
    with pytest.raises(BundleError, match="bundle.json not found"):
        load_bundle_meta(tmp_path)
    (tmp_path / "bundle.json").write_text("{not json")
    with pytest.raises(BundleError, match="not valid JSON"):
        load_bundle_meta(tmp_path)


def test_path_outside_bundle_rejected(bundle: Path) -> None:
    meta = json.loads((bundle / "bundle.json").read_text())
    meta["files"]["search"]["path"] = "../search.onnx"
    (bundle / "bundle.json").write_text(json.dumps(meta))
    with pytest.raises(BundleError, match="outside the bundle"):
        load_bundle_meta(bundle)
