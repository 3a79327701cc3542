"""ALTO end to end: a few adversarial steps → ``siamtrack-export`` (G only) → the runtime tracks a clip."""

import subprocess
from pathlib import Path

import numpy as np
import onnx
import pytest
import torch

from conftest import PYTHON, ROOT, compose_train
from siamtrack.engine.build import build_trainer
from siamtrack.data.sequences import render_sequence
from siamtrack.engine.checkpoint import load_checkpoint
from siamtrack.export.model_io import load_model
from siamtrack.models.siamfc import SiamFC
from siamtrack.runtime import load_bundle_meta, load_tracker


@pytest.fixture
def one_thread():
    """One intra-op thread: on the shared 2-core machine, two threads per process oversubscribe it."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def test_alto_train_export_generator_only_and_track(tmp_path: Path, subprocess_env, one_thread):
    cfg = compose_train("model=alto", "model.task.discriminator.width=0.125", "model.task.patch_resolution=64",
                        "trainer.max_steps=3", "trainer.ckpt_every=0")
    result = build_trainer(cfg, tmp_path / "run").fit()
    ckpt = Path(result["checkpoint"])
    assert set(load_checkpoint(ckpt)["modules"]) == {"generator", "discriminator"}

    # The export picks the generator (model.export_module) and rebuilds it as model.net.
    net, config = load_model(ckpt)
    assert isinstance(net, SiamFC) and config["model"]["export_module"] == "generator"
    stored = load_checkpoint(ckpt)["modules"]["generator"]
    assert all(torch.equal(v, stored[k]) for k, v in net.state_dict().items())

    proc = subprocess.run([PYTHON, "-m", "siamtrack.cli.export", f"checkpoint={ckpt}", f"output={tmp_path}/bundle"],
                          cwd=ROOT, env=subprocess_env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-4000:]
    assert "parity vs PyTorch" in proc.stdout
    meta = load_bundle_meta(tmp_path / "bundle")
    assert meta["family"] == "alto" and meta["head"]["type"] == "score_map"
    assert meta["geometry"]["response_size"] == 17 and meta["tracker"]["scale_num"] == 3
    # No discriminator weight made it into the graphs: D's classifier is the only [1, C, 3, 3] conv.
    shapes = {tuple(init.dims) for name in ("template", "search")
              for init in onnx.load(str(tmp_path / "bundle" / f"{name}.onnx")).graph.initializer}
    d_classifier = tuple(load_checkpoint(ckpt)["modules"]["discriminator"]["classifier.weight"].shape)
    assert d_classifier not in shapes

    seq = render_sequence(seed=11, index=0, length=10)
    tracker = load_tracker(tmp_path / "bundle")
    tracker.init(seq.frame(0), seq.boxes[0])
    boxes = np.array([tracker.update(seq.frame(i))[0] for i in range(1, len(seq))])
    assert boxes.shape == (9, 4) and np.isfinite(boxes).all() and (boxes[:, 2:] > 0).all()
