"""The EMA hook (``trainer.ema``): values against a hand loop, exact resume, validation and export on the average."""

import shutil

import pytest
import torch

from conftest import compose_train
from siamtrack.engine.build import build_trainer
from siamtrack.engine.checkpoint import load_checkpoint
from siamtrack.engine.hooks import EMA
from siamtrack.engine.settings import ConfigError
from siamtrack.export.bundle_from_checkpoint import export_checkpoint
from siamtrack.export.model_io import load_network

SETTINGS = ("trainer.ema=0.5", "trainer.max_steps=4", "trainer.ckpt_every=1")


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    root = tmp_path_factory.mktemp("ema")
    trainer = build_trainer(compose_train(*SETTINGS), root / "full")
    initial = {k: v.clone() for k, v in trainer.modules["model"].state_dict().items()}
    result = trainer.fit()
    return root, trainer, initial, result


def test_the_average_follows_a_hand_loop(run):
    root, trainer, initial, _ = run
    params = {n for n, _ in trainer.modules["model"].named_parameters()}
    average = {k: v.double() for k, v in initial.items()}
    for step in range(1, 5):
        stored = load_checkpoint(root / f"full/checkpoints/step_{step:08d}.pt")["modules"]
        weights = stored["model"]
        for k, w in weights.items():  # parameters: 0.5 * average + 0.5 * weights; buffers: copied
            average[k] = 0.5 * average[k] + 0.5 * w.double() if k in params else w.double()
        assert stored["model_ema"].keys() == weights.keys()
        for k, v in stored["model_ema"].items():
            assert torch.allclose(v.double(), average[k], rtol=1e-6, atol=1e-7), (step, k)
        assert any(not torch.equal(stored["model_ema"][k], weights[k]) for k in params), "no average kept"


def test_validation_runs_on_the_average_and_leaves_the_trained_weights(run):
    root, trainer, _, result = run
    stored = load_checkpoint(result["checkpoint"])["modules"]
    net = trainer.modules["model"]
    assert all(torch.equal(v, stored["model"][k]) for k, v in net.state_dict().items())
    trainer.hooks = [h for h in trainer.hooks if not isinstance(h, EMA)]
    net.load_state_dict(stored["model_ema"])
    assert trainer.validate() == result["final"]


def test_a_resumed_run_continues_the_average_exactly(run):
    root, *_ = run
    (root / "resumed/checkpoints").mkdir(parents=True)
    shutil.copy(root / "full/checkpoints/step_00000002.pt", root / "resumed/checkpoints")
    resumed = build_trainer(compose_train(*SETTINGS, "trainer.resume=auto"), root / "resumed")
    assert resumed.fit()["step"] == 4
    a = load_checkpoint(root / "full/checkpoints/step_00000004.pt")["modules"]
    b = load_checkpoint(root / "resumed/checkpoints/step_00000004.pt")["modules"]
    for name in ("model", "model_ema"):
        for k in a[name]:
            assert torch.allclose(a[name][k].float(), b[name][k].float(), atol=1e-6, rtol=1e-5), (name, k)


def test_export_takes_the_average_and_says_so(run, tmp_path):
    root, _, _, result = run
    net, _, weights = load_network(result["checkpoint"])
    stored = load_checkpoint(result["checkpoint"])["modules"]
    assert weights == "model_ema" and all(torch.equal(v, stored["model_ema"][k]) for k, v in net.state_dict().items())
    meta, report = export_checkpoint(result["checkpoint"], tmp_path / "bundle")
    assert meta.source["weights"] == "model_ema" and report.worst_rel <= 1e-4
    without = load_checkpoint(result["checkpoint"])
    del without["modules"]["model_ema"]  # a run without trainer.ema
    torch.save(without, tmp_path / "plain.pt")
    assert load_network(tmp_path / "plain.pt")[2] == "model"


@pytest.mark.parametrize("value, message", [(1.0, r"trainer\.ema=1\.0 must be below 1"),
                                            (-0.1, r"trainer\.ema=-0\.1 must be a finite number >= 0")])
def test_bad_decay_is_named(tmp_path, value, message):
    with pytest.raises(ConfigError, match=message):
        build_trainer(compose_train(f"trainer.ema={value}"), tmp_path)
