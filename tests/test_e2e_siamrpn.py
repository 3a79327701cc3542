"""SiamRPN end to end: siamtrack-train model=siamrpn → export → runtime tracking; exact resume."""

import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
import torch

from conftest import PYTHON, ROOT, compose_train
from siamtrack.engine.build import build_trainer
from siamtrack.engine.checkpoint import CheckpointError, load_checkpoint
from siamtrack.data.sequences import render_sequence
from siamtrack.export.bundle_from_checkpoint import export_checkpoint
from siamtrack.runtime import load_bundle_meta, load_tracker
from siamtrack.runtime.siamrpn import SiamRPNTracker


def run(module: str, *args: str, env) -> subprocess.CompletedProcess:
    proc = subprocess.run([PYTHON, "-m", module, *args], cwd=ROOT, env=env, capture_output=True, text=True,
                          timeout=600)
    assert proc.returncode == 0, f"{module} failed:\n{proc.stdout[-2000:]}\n{proc.stderr[-4000:]}"
    return proc


def test_train_export_track(tmp_path: Path, subprocess_env):
    run("siamtrack.cli.train", "experiment=tiny", "model=siamrpn", "data.train.shift=64",
        f"hydra.run.dir={tmp_path}/run", env=subprocess_env)
    ckpt = tmp_path / "run/checkpoints/step_00000004.pt"
    assert ckpt.is_file()
    # in-process export: the CLI wrapper is family-agnostic and covered by the SiamFC e2e test
    _, report = export_checkpoint(ckpt, tmp_path / "bundle", tracker_overrides={"window_influence": 0.3})
    assert report.worst_rel <= 1e-4 and "synthetic pair search loc N=3" in str(report)
    meta = load_bundle_meta(tmp_path / "bundle")
    assert meta["family"] == "siamrpn" and meta["head"]["type"] == "rpn"
    assert meta["tracker"]["window_influence"] == 0.3 and len(meta["anchors"]["boxes"]) == 5 * 17 * 17

    tracker = load_tracker(tmp_path / "bundle", threads=1)
    assert isinstance(tracker, SiamRPNTracker)
    seq = render_sequence(seed=11, index=0, length=10)
    tracker.init(seq.frame(0), seq.boxes[0])
    for i in range(1, len(seq)):
        result = tracker.track(seq.frame(i))
        assert np.isfinite(result.box).all() and (result.box[2:] > 0).all() and 0 <= result.score <= 1
        assert len(result.candidates) == meta["tracker"]["top_k"]


def test_resume_continues_exactly(tmp_path: Path):
    """Anchor sampling, warm-up and freezing are pure functions of pairs and step: a run resumed
    from its step-2 checkpoint (inside both the warm-up and the frozen phase) ends where an
    uninterrupted one does."""
    overrides = ("model=siamrpn", "schedule.warmup_steps=3", "model.hooks.freeze_backbone.steps=3")
    full = build_trainer(compose_train(*overrides), tmp_path / "full")
    full.fit()
    (tmp_path / "resumed/checkpoints").mkdir(parents=True)
    shutil.copy(tmp_path / "full/checkpoints/step_00000002.pt", tmp_path / "resumed/checkpoints")
    resumed = build_trainer(compose_train(*overrides, "trainer.resume=auto"), tmp_path / "resumed")
    assert resumed.fit()["step"] == 4
    a, b = full.task.model.state_dict(), resumed.task.model.state_dict()
    for k in a:
        assert torch.allclose(a[k].float(), b[k].float(), atol=1e-6, rtol=1e-5), k


def test_init_from_siamfc_backbone(tmp_path: Path):
    """trainer.init_from copies a SiamFC run's backbone (and nothing else) into a fresh SiamRPN;
    a backbone of another width is refused, naming the tensor."""
    fc = build_trainer(compose_train("trainer.max_steps=1"), tmp_path / "fc")
    ckpt = fc.fit()["checkpoint"]
    rpn = build_trainer(compose_train("model=siamrpn", f"trainer.init_from={ckpt}"),
                        tmp_path / "rpn")
    head_before = {k: v.clone() for k, v in rpn.task.model.head.state_dict().items()}
    rpn.maybe_init()
    source = load_checkpoint(ckpt)["modules"]["model"]
    backbone = rpn.task.model.backbone.state_dict()
    assert backbone and all(torch.equal(v, source[f"backbone.{k}"]) for k, v in backbone.items())
    assert all(torch.equal(v, head_before[k]) for k, v in rpn.task.model.head.state_dict().items())

    wide = build_trainer(compose_train("model=siamrpn", "model.net.backbone.width=0.75", f"trainer.init_from={ckpt}"),
                         tmp_path / "wide")
    with pytest.raises(CheckpointError, match=r"backbone\..*has shape"):
        wide.maybe_init()
    typo = build_trainer(compose_train("model=siamrpn", f"trainer.init_from={ckpt}",
                                       "trainer.init_prefixes=[backbon.]"), tmp_path / "typo")
    with pytest.raises(CheckpointError, match="matches no tensor"):
        typo.maybe_init()

    # A resumed run keeps its own weights: init_from is not read (here it no longer exists).
    resumed = build_trainer(compose_train("trainer.resume=auto", f"trainer.init_from={tmp_path / 'gone.pt'}",
                                          "trainer.max_steps=2"), tmp_path / "fc")
    assert resumed.fit()["step"] == 2


def test_siamrpn_experiment_recipe_composes():
    """experiment=siamrpn selects the model and the recipe the README and the comparison script use."""
    from hydra import compose, initialize_config_dir

    from siamtrack.configs import CONFIG_DIR

    with initialize_config_dir(config_dir=CONFIG_DIR, version_base="1.3"):
        cfg = compose("train", overrides=["experiment=siamrpn"])
    assert cfg.model.family == "siamrpn" and cfg.data.train.shift == 64.0
    assert cfg.data.train.aspect.prob == 1.0 and cfg.trainer.grad_clip == 5.0 and cfg.optim.lr_end == 1e-3
    assert cfg.data.train.swap_prob == 0.5 and cfg.model.task.assign.neg_iou == cfg.model.task.assign.pos_iou
    assert cfg.model.task.assign.best_positive and cfg.model.task.positive_weighting == "pair"
    assert cfg.model.task.assign.num_samples - cfg.model.task.assign.max_pos > 17 * 17 * 5  # every anchor labelled
