"""SiamRPN training through the trainer: staged recipe resumes exactly, transfer from SiamFC, the recipe config.

Train → export → parity → runtime tracking is test_model_contract.py's.
"""

import shutil
from pathlib import Path

import pytest
import torch

from conftest import compose_train
from siamtrack.configs import compose_config
from siamtrack.engine.build import build_trainer
from siamtrack.engine.checkpoint import CheckpointError, load_checkpoint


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
    cfg = compose_config("train", ["experiment=siamrpn"])
    assert cfg.model.family == "siamrpn" and cfg.data.train.shift == 64.0
    assert cfg.data.train.aspect.prob == 1.0 and cfg.trainer.grad_clip == 5.0 and cfg.optim.lr_end == 1e-3
    assert cfg.data.train.swap_prob == 0.5 and cfg.model.task.assign.neg_iou == cfg.model.task.assign.pos_iou
    assert cfg.model.task.assign.best_positive and cfg.model.task.positive_weighting == "pair"
    assert cfg.model.task.assign.num_samples - cfg.model.task.assign.max_pos > 17 * 17 * 5  # every anchor labelled
