"""ALTO's export: only the generator G becomes the bundle (``model.export_module``), with no weight of D.

Training, parity and tracking of ALTO's bundle are test_model_contract.py's.
"""

from pathlib import Path

import onnx
import pytest
import torch

from conftest import compose_train
from siamtrack.engine.build import build_trainer
from siamtrack.engine.checkpoint import load_checkpoint
from siamtrack.export.bundle_from_checkpoint import export_checkpoint
from siamtrack.export.model_io import load_model
from siamtrack.models.siamfc import SiamFC


@pytest.fixture
def one_thread():
    """One intra-op thread: on the shared 2-core machine, two threads per process oversubscribe it."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def test_alto_exports_the_generator_only(tmp_path: Path, one_thread):
    cfg = compose_train("model=alto", "model.task.discriminator.width=0.125", "model.task.patch_resolution=64",
                        "trainer.max_steps=1", "trainer.ckpt_every=0", "data.val=null")
    ckpt = Path(build_trainer(cfg, tmp_path / "run").fit()["checkpoint"])
    assert set(load_checkpoint(ckpt)["modules"]) == {"generator", "discriminator"}

    # The export picks the generator (model.export_module) and rebuilds it as model.net.
    net, config = load_model(ckpt)
    assert isinstance(net, SiamFC) and config["model"]["export_module"] == "generator"
    stored = load_checkpoint(ckpt)["modules"]["generator"]
    assert all(torch.equal(v, stored[k]) for k, v in net.state_dict().items())

    typed, report = export_checkpoint(ckpt, tmp_path / "bundle")
    meta = typed.to_dict()
    assert meta["family"] == "alto" and meta["head"]["type"] == "score_map" and report.worst_rel <= 1e-4
    assert meta["geometry"]["response_size"] == 17 and meta["tracker"]["scale_num"] == 3
    assert meta["source"]["weights"] == "generator"
    # No discriminator weight made it into the graphs: D's classifier is the only [1, C, 3, 3] conv.
    shapes = {tuple(init.dims) for name in ("template", "search")
              for init in onnx.load(str(tmp_path / "bundle" / f"{name}.onnx")).graph.initializer}
    d_classifier = tuple(load_checkpoint(ckpt)["modules"]["discriminator"]["classifier.weight"].shape)
    assert d_classifier not in shapes
