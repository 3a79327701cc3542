"""SiamResNet22, ensemble and fusion bundles: the grid and outputs each family exports, and its validation maps.

The runtime has no family-specific code: each bundle is tracked by the score-map
tracker through ``head.type == "score_map"`` and ``head.response_output``.
Training, parity and torch-vs-onnxruntime tracking of every family are
test_model_contract.py's.
"""

import json

import pytest
import torch
from hydra.utils import instantiate
from omegaconf import OmegaConf

from conftest import compose_train
from siamtrack.export.bundle_from_checkpoint import spec_from_config, synthetic_pair
from siamtrack.export.onnx_export import export_bundle
from siamtrack.runtime import ScoreMapTracker, load_bundle_meta, load_tracker

# family -> (stride and side of the tracked response, names of the search graph's outputs)
EXPECTED = {
    "siamresnet22": (8, 17, ["response"]),
    "ensemble": (8, 17, ["response", "response_sn", "response_dn"]),
    "fusion": (4, 33, ["response", "response_shallow", "response_deep"]),
}


@pytest.fixture(scope="module", params=sorted(EXPECTED))
def built(request, tmp_path_factory):
    """The family's network and task from its config (experiment=tiny), untrained, and its bundle."""
    family = request.param
    cfg = compose_train(f"model={family}")
    torch.manual_seed(0)
    model = instantiate(cfg.model.net).eval()
    task = instantiate(cfg.model.task)(model=model)
    spec = spec_from_config(OmegaConf.to_container(cfg, resolve=True))
    folder = tmp_path_factory.mktemp(family)
    meta, _ = export_bundle(model, spec, folder, real_pair=synthetic_pair(spec))
    return family, task, meta, folder


def test_validation_reports_each_map(built):
    family, task, *_ = built
    g = torch.Generator().manual_seed(0)
    batch = {"exemplar": torch.rand(2, 3, 127, 127, generator=g) * 255,
             "search": torch.rand(2, 3, 255, 255, generator=g) * 255,
             "box": torch.tensor([[100.0, 90.0, 40.0, 30.0], [120.0, 110.0, 30.0, 50.0]])}
    values = task.validate(batch)
    extra = {"ensemble": {"loss_sn", "loss_dn"}, "fusion": {"loss_shallow", "loss_deep"}}.get(family, set())
    assert {"loss", "peak_error_px", "within_radius"} | extra <= set(values)
    assert all(v.shape == (2,) and torch.isfinite(v).all() for v in values.values())


def test_bundle_describes_a_score_map_head_on_a_consistent_grid(built):
    family, _, typed, out = built
    stride, size, outputs = EXPECTED[family]
    assert load_bundle_meta(out) == typed
    meta = typed.to_dict()  # the bundle.json content
    assert json.loads((out / "bundle.json").read_text()) == meta and meta["family"] == family
    assert meta["head"]["type"] == "score_map" and meta["head"]["response_output"] == "response"
    assert meta["geometry"]["total_stride"] == stride and meta["geometry"]["response_size"] == size
    shapes = {o["name"]: o["shape"] for o in meta["graphs"]["search"]["outputs"]}
    assert list(shapes) == outputs and shapes["response"] == ["N", 1, size, size]
    if family == "fusion":
        assert shapes["response_deep"] == ["N", 1, 17, 17] and meta["tracker"]["response_up"] == 8
    assert isinstance(load_tracker(out, threads=1), ScoreMapTracker)
