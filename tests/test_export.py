"""ONNX export: bundle content and parity (torch vs onnxruntime tracking of every family: test_model_contract.py)."""

import json

import numpy as np
import pytest
import torch

from siamtrack.data.sequences import render_sequence
from siamtrack.export.bundle_from_checkpoint import spec_from_config, synthetic_pair
from siamtrack.export.onnx_export import export_bundle
from siamtrack.export.parity import ParityError, check_parity
from siamtrack.export.torch_backend import TorchBackend, torch_tracker
from siamtrack.models.backbones.alexnet import AlexNet
from siamtrack.models.heads import XCorr
from siamtrack.models.siamfc import SiamFC
from siamtrack.runtime import load_bundle_meta, load_tracker, run_tracker, tracker_from_backend
from siamtrack.runtime.bundle import sha256_file
from conftest import compose_train
from test_runtime_bundle import make_toy_bundle
from omegaconf import OmegaConf


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    torch.manual_seed(0)
    model = SiamFC(AlexNet(width=0.25), XCorr()).eval()
    with torch.no_grad():  # non-trivial BN statistics, so the export must carry them
        for m in model.modules():
            if isinstance(m, torch.nn.BatchNorm2d):
                m.running_mean.uniform_(-1, 1)
                m.running_var.uniform_(0.5, 2)
    config = OmegaConf.to_container(compose_train(), resolve=True)
    spec = spec_from_config(config)
    out = tmp_path_factory.mktemp("bundle")
    meta, report = export_bundle(model, spec, out, real_pair=synthetic_pair(spec))
    return model, meta, report, out


def test_bundle_json_describes_everything_the_runtime_needs(exported):
    _, typed, _, out = exported
    meta = typed.to_dict()  # the bundle.json content
    on_disk = json.loads((out / "bundle.json").read_text())
    assert on_disk == meta
    assert meta["geometry"] == {"exemplar_size": 127, "search_size": 255, "total_stride": 8,
                                "response_size": 17, "context": 0.5}
    assert meta["graphs"]["search"]["inputs"][0]["shape"] == ["N", 3, 255, 255]
    assert meta["graphs"]["search"]["outputs"][0]["shape"] == ["N", 1, 17, 17]
    assert meta["tracker"]["scale_num"] == 3 and meta["tracker"]["scale_step"] == 1.0375
    assert meta["input"]["colour_order"] == "BGR" and meta["opset"] == 17
    for name in ("template", "search"):
        assert meta["files"][name]["sha256"] == sha256_file(out / f"{name}.onnx")
    load_bundle_meta(out)  # verifies hashes


def test_parity_report_covers_random_and_real_inputs_for_n1_and_n3(exported):
    _, _, report, _ = exported
    names = [c.name for c in report.cases]
    for src in ("random#1", "random#2", "synthetic pair"):
        assert f"{src} search response N=1" in names and f"{src} search response N=3" in names
    assert report.worst_rel <= 1e-4


def test_parity_check_fails_when_graphs_and_model_differ(exported):
    model, meta, _, out = exported
    changed = SiamFC(AlexNet(width=0.25), XCorr()).eval()
    changed.load_state_dict(model.state_dict())
    with torch.no_grad():
        changed.backbone.conv5.weight.mul_(1.01)
    with pytest.raises(ParityError, match="parity"):
        check_parity(changed, out, meta)


def test_torch_backend_through_the_registry_equals_the_torch_tracker(exported):
    model, meta, _, out = exported
    seq = render_sequence(seed=5, index=1, length=10)
    frames = [seq.frame(i) for i in range(len(seq))]
    via_registry = run_tracker(load_tracker(out, backend="torch", model=model), frames, seq.boxes[0])
    # what torch_tracker always built: the runtime's tracker on a TorchBackend of the model
    direct = run_tracker(tracker_from_backend(TorchBackend(None, meta, model=model), meta), frames, seq.boxes[0])
    in_memory = run_tracker(torch_tracker(model, meta), frames, seq.boxes[0])
    for run in (via_registry, in_memory):
        np.testing.assert_array_equal(run.boxes, direct.boxes)
        np.testing.assert_array_equal(run.scores, direct.scores)
    with pytest.raises(ValueError, match="exactly one of model"):
        load_tracker(out, backend="torch")


def test_graphs_carry_the_input_convention_in_metadata_props(exported):
    import onnxruntime as ort

    _, meta, _, out = exported
    for graph in ("template", "search"):
        props = ort.InferenceSession(str(out / f"{graph}.onnx")).get_modelmeta().custom_metadata_map
        assert props["siamtrack.graph"] == graph and props["siamtrack.family"] == "siamfc"
        assert json.loads(props["siamtrack.input"]) == meta.input.to_dict()
        assert json.loads(props["siamtrack.input"])["colour_order"] == "BGR"
        assert json.loads(props["siamtrack.geometry"]) == meta.geometry.to_dict()
        assert props["siamtrack.format_version"] == str(meta.format_version) and props["siamtrack.head"] == "score_map"


def test_retune_bakes_tracker_settings_into_a_copy_that_tracks_as_the_override_does(exported, tmp_path):
    from siamtrack.eval.bundles import BundleTrackerFactory
    from siamtrack.export.retune import retune_bundle

    _, meta, _, out = exported
    overrides = {"window_influence": 0.3, "scale_step": 1.06}
    tuned = retune_bundle(out, tmp_path / "tuned", overrides)
    assert tuned.tracker == {**meta.tracker, **overrides}
    assert tuned.source["retuned"] == {"tracker_before": dict(meta.tracker), "overrides": overrides}
    for entry in meta.files.values():  # the graphs are the same bytes
        assert (tmp_path / "tuned" / entry.path).read_bytes() == (out / entry.path).read_bytes()
    clip = render_sequence(seed=5, index=0, length=12)
    frames = [clip.frame(i) for i in range(len(clip))]
    boxes = run_tracker(load_tracker(tmp_path / "tuned"), frames, clip.boxes[0]).boxes
    expected = run_tracker(BundleTrackerFactory(out, overrides)(), frames, clip.boxes[0]).boxes
    default = run_tracker(load_tracker(out), frames, clip.boxes[0]).boxes
    np.testing.assert_array_equal(boxes, expected)
    assert not np.array_equal(boxes, default)  # the settings matter on this clip
    # Retuned again, in place: "before" stays the exported settings, the overrides accumulate.
    again = retune_bundle(tmp_path / "tuned", tmp_path / "tuned", {"scale_lr": 0.4})
    assert again.tracker == {**meta.tracker, **overrides, "scale_lr": 0.4}
    assert again.source["retuned"] == {"tracker_before": dict(meta.tracker), "overrides": {**overrides,
                                                                                         "scale_lr": 0.4}}


@pytest.mark.parametrize("overrides, error", [
    ({}, r"needs tracker overrides"),
    ({"window_influenc": 0.3}, r"tracker option\(s\) \['window_influenc'\] are not in this bundle's tracker block"),
    ({"window_influence": 1.5}, r"tracker\.window_influence=1\.5 must be a number in \[0, 1\]"),
])
def test_retune_refuses_bad_settings_and_leaves_the_output_as_it_was(exported, tmp_path, overrides, error):
    import shutil

    from siamtrack.export.retune import retune_bundle

    _, _, _, out = exported
    target = tmp_path / "existing"
    shutil.copytree(out, target)
    before = {p.name: p.read_bytes() for p in target.iterdir()}
    with pytest.raises(ValueError, match=error):  # BundleError is a ValueError too
        retune_bundle(out, target, overrides)
    assert {p.name: p.read_bytes() for p in target.iterdir()} == before
    assert [p.name for p in tmp_path.iterdir()] == ["existing"]  # no staging folder left behind


def test_export_cli_retunes_a_bundle_and_refuses_checkpoint_and_bundle_together(exported, tmp_path):
    from siamtrack.cli.export import _export
    from siamtrack.configs import compose_config

    _, meta, _, out = exported
    _export(compose_config("export", [f"bundle={out}", f"output={tmp_path / 'cli'}", "+tracker.scale_lr=0.3"]))
    assert load_bundle_meta(tmp_path / "cli").tracker == {**meta.tracker, "scale_lr": 0.3}
    with pytest.raises(SystemExit, match="give checkpoint= or bundle=, not both"):
        _export(compose_config("export", [f"bundle={out}", "checkpoint=x.pt", f"output={tmp_path / 'b'}",
                                          "+tracker.scale_lr=0.3"]))
    with pytest.raises(SystemExit, match=r"error: .*'scale_lrr'.*\nnothing was written to"):
        _export(compose_config("export", [f"bundle={out}", f"output={tmp_path / 'c'}", "+tracker.scale_lrr=0.3"]))
    assert not (tmp_path / "b").exists() and not (tmp_path / "c").exists()


def test_retune_adds_an_optional_tracker_key_only_when_allowed(tmp_path):
    from siamtrack.cli.export import _export
    from siamtrack.configs import compose_config

    old = make_toy_bundle(tmp_path / "old")  # exported before tracker.template_rate existed
    assert "template_rate" not in load_bundle_meta(old).tracker
    args = [f"bundle={old}", f"output={tmp_path / 'new'}", "+tracker.template_rate=0.03"]
    with pytest.raises(SystemExit, match=r"\['template_rate'\] are not in this bundle's tracker block.*"
                                         r"tracker_allow_new=true"):
        _export(compose_config("export", args))
    assert not (tmp_path / "new").exists()
    with pytest.raises(SystemExit, match=r"tracker\.template_rate=2\.0 must be a number in \[0, 1\]"):
        _export(compose_config("export", [*args[:2], "+tracker.template_rate=2.0", "tracker_allow_new=true"]))
    _export(compose_config("export", [*args, "tracker_allow_new=true"]))
    tuned = load_bundle_meta(tmp_path / "new")
    assert tuned.tracker["template_rate"] == 0.03 and tuned.params.template_rate == 0.03
    assert tuned.source["retuned"]["overrides"] == {"template_rate": 0.03}


#: Run first in a subprocess: every module of the train extra unimportable, as in ``pip install siamtrack``.
WITHOUT_TRAIN_EXTRA = ("import sys\n"
                       "sys.modules.update(dict.fromkeys(('torch', 'torchvision', 'tensorboard', 'onnx', 'onnxscript')))\n")


def test_retune_runs_without_the_train_extra_and_checkpoint_export_names_it(tmp_path, subprocess_env):
    import subprocess

    from conftest import PYTHON

    old = make_toy_bundle(tmp_path / "old")
    app = WITHOUT_TRAIN_EXTRA + "from siamtrack.cli.export import main\nsys.argv[0] = 'siamtrack-export'\nmain()\n"

    def run(*args: str) -> subprocess.CompletedProcess:
        return subprocess.run([PYTHON, "-c", app, *args], cwd=tmp_path, env=subprocess_env, capture_output=True,
                              text=True, timeout=120)

    tuned = run(f"bundle={old}", f"output={tmp_path / 'new'}", "+tracker.window_influence=0.25")
    assert tuned.returncode == 0, tuned.stderr
    meta = load_bundle_meta(tmp_path / "new")
    assert meta.tracker == {**load_bundle_meta(old).tracker, "window_influence": 0.25}
    refused = run(f"checkpoint={tmp_path / 'x.pt'}", f"output={tmp_path / 'never'}")
    assert refused.returncode == 1 and not (tmp_path / "never").exists()
    assert refused.stderr.strip().endswith("needs the train extra (torch, torchvision, tensorboard, onnx, onnxscript "
                                           "not installed): pip install 'siamtrack[train]'"), refused.stderr
