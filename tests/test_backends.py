"""The backend registry: backends by name, lazily imported, one file (or one registration) to add one.

That naming the torch backend imports no torch is checked in ``test_runtime.py`` (``NO_TORCH_CHILD``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from siamtrack.runtime import OrtBackend, ScoreMapTracker, load_tracker, run_tracker
from siamtrack.runtime.backends import BACKENDS, backend_names, create_backend, get_backend, register_backend
from test_runtime_bundle import make_square_clip, make_toy_bundle



@pytest.fixture(scope="module")
def toy_bundle(tmp_path_factory) -> Path:
    return make_toy_bundle(tmp_path_factory.mktemp("bundle") / "toy")


class Echo:
    """A test backend: the onnxruntime one underneath, counting calls and recording its options."""

    def __init__(self, bundle_dir, meta, **options) -> None:
        self.inner = OrtBackend(bundle_dir, meta, threads=1)
        self.options, self.calls = options, 0

    def template(self, exemplar):
        return self.inner.template(exemplar)

    def search(self, crops, template_outputs):
        self.calls += 1
        return self.inner.search(crops, template_outputs)


def test_the_builtin_backends_are_known_by_name():
    assert {"onnxruntime", "torch"} <= set(backend_names())
    assert get_backend("onnxruntime") is OrtBackend  # found as siamtrack/runtime/backends/onnxruntime.py


def test_an_unknown_backend_is_named_with_the_known_ones(toy_bundle):
    with pytest.raises(ValueError, match=r"unknown backend 'tensorrt'; known backends: \[.*'onnxruntime'.*'torch'"):
        load_tracker(toy_bundle, backend="tensorrt")


def test_a_registered_backend_serves_load_tracker_with_its_options(toy_bundle, monkeypatch):
    monkeypatch.setitem(BACKENDS, "echo", Echo)
    tracker = load_tracker(toy_bundle, backend="echo", device="dsp0")
    assert isinstance(tracker, ScoreMapTracker) and isinstance(tracker.backend, Echo)
    assert tracker.backend.options == {"device": "dsp0"}
    frames, boxes = make_square_clip(6)
    mine = run_tracker(tracker, frames, boxes[0])
    reference = run_tracker(load_tracker(toy_bundle, threads=1), frames, boxes[0])
    assert tracker.backend.calls == 5
    np.testing.assert_array_equal(mine.boxes, reference.boxes)


def test_a_backend_named_by_module_path_is_imported_on_first_use(toy_bundle, monkeypatch):
    monkeypatch.setitem(BACKENDS, "lazy", "test_backends:Echo")
    register_backend("lazy", "test_backends:Echo")
    assert BACKENDS["lazy"] == "test_backends:Echo"  # nothing imported yet
    from siamtrack.runtime import load_bundle_meta

    backend = create_backend("lazy", toy_bundle, load_bundle_meta(toy_bundle))
    assert type(backend).__name__ == "Echo" and callable(BACKENDS["lazy"])


class Strict:
    """A test backend with named options only (so the registry can tell an option it does not take)."""

    def __init__(self, bundle_dir, meta, device: str = "cpu") -> None:
        self.inner, self.device = OrtBackend(bundle_dir, meta, threads=1), device

    def template(self, exemplar):
        return self.inner.template(exemplar)

    def search(self, crops, template_outputs):
        return self.inner.search(crops, template_outputs)


def test_register_backend_decorates_a_factory_and_returns_it(monkeypatch):
    monkeypatch.setattr("siamtrack.runtime.backends.BACKENDS", dict(BACKENDS))
    from siamtrack.runtime import backends

    assert backends.register_backend("strict")(Strict) is Strict
    assert backends.BACKENDS["strict"] is Strict and "strict" in backends.backend_names()


def test_an_option_the_backend_does_not_take_is_refused_naming_its_options(toy_bundle, monkeypatch):
    from siamtrack.runtime.backends import backend_options

    monkeypatch.setitem(BACKENDS, "strict", Strict)
    assert backend_options("strict") == ("device",) and backend_options("onnxruntime") == ("providers", "threads")
    with pytest.raises(ValueError, match=r"backend 'strict' takes no option\(s\) \['threads'\]; its options: "
                                         r"\['device'\]"):
        load_tracker(toy_bundle, backend="strict", threads=1)
    assert load_tracker(toy_bundle, backend="strict", device="dsp").backend.device == "dsp"


def test_the_apps_helper_reads_a_backend_node_and_the_threads_shorthand(toy_bundle, monkeypatch):
    from siamtrack.runtime.settings import app_backend, backend_settings, bundle_tracker_factory

    monkeypatch.setitem(BACKENDS, "strict", Strict)
    assert backend_settings({"name": "strict", "device": "dsp"}) == ("strict", {"device": "dsp"})
    assert backend_settings("onnxruntime", threads=2, providers=["CPUExecutionProvider"]) == (
        "onnxruntime", {"threads": 2, "providers": ["CPUExecutionProvider"]})
    assert backend_settings("strict", {"device": "x"}) == ("strict", {"device": "x"})  # bench's backend_options
    with pytest.raises(ValueError, match=r"unknown backend 'tensorrt'; known backends: \[.*'onnxruntime'"):
        backend_settings({"name": "tensorrt"})
    with pytest.raises(ValueError, match=r"backend names no backend .*; give backend=<name>, one of \["):
        backend_settings({"device": "dsp"})
    settings = app_backend({"backend": {"name": "strict", "device": "dsp"}, "threads": None, "providers": None})
    tracker = bundle_tracker_factory(toy_bundle, **settings)()
    assert isinstance(tracker.backend, Strict) and tracker.backend.device == "dsp"
