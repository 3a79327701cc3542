"""SiamFC end to end through the console apps: train a few steps → export → track a clip."""

import subprocess
from pathlib import Path

import cv2
import numpy as np

from conftest import PYTHON, ROOT
from siamtrack.data.sequences import render_sequence
from siamtrack.runtime import load_bundle_meta


def run(module: str, *args: str, env) -> subprocess.CompletedProcess:
    proc = subprocess.run([PYTHON, "-m", module, *args], cwd=ROOT, env=env, capture_output=True, text=True,
                          timeout=600)
    assert proc.returncode == 0, f"{module} failed:\n{proc.stdout[-2000:]}\n{proc.stderr[-4000:]}"
    return proc


def test_train_export_track(tmp_path: Path, subprocess_env, caplog):
    run("siamtrack.cli.train", "experiment=tiny", f"hydra.run.dir={tmp_path}/run", env=subprocess_env)
    ckpt = tmp_path / "run/checkpoints/step_00000004.pt"
    assert ckpt.is_file() and "val @ step 4" in (tmp_path / "run/train.log").read_text()

    exported = run("siamtrack.cli.export", f"checkpoint={ckpt}", f"output={tmp_path}/bundle",
                   "+tracker.window_influence=0.3", env=subprocess_env)
    # The parity report is logged: on the console as plain lines, and no log file (export writes no run folder).
    assert any(line.startswith("parity vs PyTorch") for line in exported.stdout.splitlines())
    assert f"wrote bundle {tmp_path / 'bundle'}" in exported.stdout and not (ROOT / "export.log").exists()
    from siamtrack.cli.export import _export
    from siamtrack.configs import compose_config

    _export(compose_config("export", [f"checkpoint={ckpt}", f"output={tmp_path}/again"]))
    assert any(r.name == "siamtrack.cli.export" and "parity vs PyTorch" in r.getMessage() for r in caplog.records)
    meta = load_bundle_meta(tmp_path / "bundle").to_dict()
    assert meta["family"] == "siamfc" and meta["tracker"]["window_influence"] == 0.3

    seq = render_sequence(seed=11, index=0, length=10)
    frames = tmp_path / "frames"
    frames.mkdir()
    for i in range(len(seq)):
        cv2.imwrite(str(frames / f"{i:04d}.png"), seq.frame(i))
    x, y, w, h = seq.boxes[0]
    run("siamtrack.cli.track", f"bundle={tmp_path}/bundle", f"input={frames}", f"box=[{x},{y},{w},{h}]",
        f"output={tmp_path}/track", "show_progress=false", env=subprocess_env)
    boxes = np.loadtxt(tmp_path / "track/boxes.txt", delimiter=",", ndmin=2)
    assert "tracked 10 frames at" in (tmp_path / "track/track.log").read_text()  # Hydra's log beside the results
    assert boxes.shape == (10, 4) and np.isfinite(boxes).all() and (boxes[:, 2:] > 0).all()


def test_export_names_a_missing_checkpoint(tmp_path: Path, subprocess_env):
    missing = subprocess.run([PYTHON, "-m", "siamtrack.cli.export", f"checkpoint={tmp_path}/nope.pt",
                              f"output={tmp_path}/b"], cwd=ROOT, env=subprocess_env, capture_output=True, text=True,
                             timeout=300)
    assert missing.returncode != 0 and "nope.pt" in missing.stderr


def test_export_rejects_unknown_tracker_option(tmp_path: Path, subprocess_env):
    run("siamtrack.cli.train", "experiment=tiny", "trainer.max_steps=1", f"hydra.run.dir={tmp_path}/run",
        env=subprocess_env)
    bad = subprocess.run([PYTHON, "-m", "siamtrack.cli.export", f"checkpoint={tmp_path}/run/checkpoints/step_00000001.pt",
                          f"output={tmp_path}/b", "+tracker.window_influense=0.3"], cwd=ROOT, env=subprocess_env,
                         capture_output=True, text=True, timeout=300)
    assert bad.returncode != 0 and "window_influense" in bad.stderr
