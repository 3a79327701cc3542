"""A torchvision that cannot load (a CUDA build beside a CPU torch): SiamFC still trains and exports, the rest says why."""

from __future__ import annotations

import json
import subprocess

from conftest import PYTHON, ROOT

#: What the package index's torchvision raises on import beside a CPU torch of the same release.
BROKEN = 'raise RuntimeError("operator torchvision::nms does not exist")\n'

PROBE = """
import json, sys
from hydra import compose, initialize_config_dir
from siamtrack.configs import CONFIG_DIR
from siamtrack.engine.build import build_trainer
from siamtrack.engine.settings import ConfigError
from siamtrack.torchvision_loader import TorchvisionUnavailable, load_torchvision

def trainer(*overrides):
    with initialize_config_dir(config_dir=CONFIG_DIR, version_base="1.3"):
        cfg = compose("train", overrides=["experiment=tiny", "run_name=t", "trainer.max_steps=2", *overrides])
    return build_trainer(cfg, sys.argv[1] + "/" + str(len(overrides)))

out = {}
try:
    load_torchvision("the probe")
except TorchvisionUnavailable as exc:
    out["load"] = str(exc)
out["siamfc_steps"] = trainer().fit()["step"]  # experiment=tiny: images_every=0
from siamtrack.engine.checkpoint import find_latest
from siamtrack.export.bundle_from_checkpoint import export_checkpoint
export_checkpoint(find_latest(sys.argv[1] + "/0/checkpoints"), sys.argv[1] + "/bundle")  # head type from its task
out["imported"] = "torchvision" in sys.modules
for key, overrides in (("images", ["trainer.images_every=500"]), ("siamrpn", ["model=siamrpn"])):
    try:
        trainer(*overrides)
    except ConfigError as exc:
        out[key] = str(exc)
print(json.dumps(out))
"""


def test_a_torchvision_that_cannot_load_stops_only_what_needs_it(tmp_path, subprocess_env):
    (tmp_path / "fake" / "torchvision").mkdir(parents=True)
    (tmp_path / "fake" / "torchvision" / "__init__.py").write_text(BROKEN)
    env = dict(subprocess_env, PYTHONPATH=f"{tmp_path / 'fake'}:{ROOT}")
    proc = subprocess.run([PYTHON, "-c", PROBE, str(tmp_path / "runs")], cwd=tmp_path, env=env, capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    assert out["load"].startswith("the probe needs torchvision, which cannot load beside torch ")
    assert "operator torchvision::nms does not exist" in out["load"]
    assert "both from PyTorch's CPU wheel index" in out["load"]
    assert out["siamfc_steps"] == 2 and out["imported"] is False
    assert out["images"].startswith("trainer.images_every=500 (boxes drawn into TensorBoard images) needs torchvision")
    assert out["images"].endswith("; or set trainer.images_every=0")
    assert "cannot be loaded: the siamrpn family needs torchvision" in out["siamrpn"]
