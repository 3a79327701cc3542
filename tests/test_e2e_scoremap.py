"""SiamResNet22, ensemble and fusion end to end: train a few steps → export → parity → runtime tracks a clip.

The runtime has no family-specific code: each bundle is tracked by the score-map
tracker through ``head.type == "score_map"`` and ``head.response_output``.
"""

import numpy as np
import pytest

from conftest import compose_train
from siamtrack.engine.build import build_trainer
from siamtrack.data.sequences import render_sequence
from siamtrack.export.bundle_from_checkpoint import export_checkpoint
from siamtrack.export.model_io import load_model
from siamtrack.export.torch_backend import torch_tracker
from siamtrack.runtime import ScoreMapTracker, load_bundle_meta, load_tracker

# family -> (stride and side of the tracked response, names of the search graph's outputs)
EXPECTED = {
    "siamresnet22": (8, 17, ["response"]),
    "ensemble": (8, 17, ["response", "response_sn", "response_dn"]),
    "fusion": (4, 33, ["response", "response_shallow", "response_deep"]),
}


@pytest.fixture(scope="module", params=sorted(EXPECTED))
def exported(request, tmp_path_factory):
    family = request.param
    root = tmp_path_factory.mktemp(family)
    cfg = compose_train(f"model={family}", "trainer.max_steps=2", "data.val.length=2")
    result = build_trainer(cfg, root / "run").fit()
    meta, report = export_checkpoint(result["checkpoint"], root / "bundle")
    return family, result, meta, report, root / "bundle"


def test_training_ran_and_reports_each_map(exported):
    family, result, *_ = exported
    assert result["step"] == 2 and np.isfinite(result["final"]["loss"])
    extra = {"ensemble": {"loss_sn", "loss_dn"}, "fusion": {"loss_shallow", "loss_deep"}}.get(family, set())
    assert {"loss", "peak_error_px", "within_radius"} | extra <= set(result["final"])


def test_bundle_describes_a_score_map_head_on_a_consistent_grid(exported):
    family, _, meta, _, out = exported
    stride, size, outputs = EXPECTED[family]
    assert load_bundle_meta(out) == meta and meta["family"] == family
    assert meta["head"]["type"] == "score_map" and meta["head"]["response_output"] == "response"
    assert meta["geometry"]["total_stride"] == stride and meta["geometry"]["response_size"] == size
    shapes = {o["name"]: o["shape"] for o in meta["graphs"]["search"]["outputs"]}
    assert list(shapes) == outputs and shapes["response"] == ["N", 1, size, size]
    if family == "fusion":
        assert shapes["response_deep"] == ["N", 1, 17, 17] and meta["tracker"]["response_up"] == 8


def test_parity_covers_every_output(exported):
    family, _, meta, report, _ = exported
    names = {c.name for c in report.cases}
    for out in EXPECTED[family][2]:
        assert f"synthetic pair search {out} N=3" in names and f"random#1 search {out} N=1" in names
    assert report.worst_rel <= 1e-4


def test_runtime_tracks_a_clip_like_the_torch_model(exported):
    _, result, meta, _, out = exported
    seq = render_sequence(seed=5, index=2, length=8)
    onnx_t = load_tracker(out, threads=1)
    assert isinstance(onnx_t, ScoreMapTracker)
    torch_t = torch_tracker(load_model(result["checkpoint"])[0], meta)
    onnx_t.init(seq.frame(0), seq.boxes[0])
    torch_t.init(seq.frame(0), seq.boxes[0])
    for i in range(1, len(seq)):
        box_o, score_o = onnx_t.update(seq.frame(i))
        box_t, score_t = torch_t.update(seq.frame(i))
        assert np.isfinite(box_o).all() and box_o[2] > 0 and box_o[3] > 0
        assert np.abs(box_o - box_t).max() <= 0.5, f"frame {i}: {box_o} vs {box_t}"
        assert score_o == pytest.approx(score_t, rel=1e-3, abs=1e-5)
