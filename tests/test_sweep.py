"""Hydra multirun training sweeps: one folder per run, config saved, a summary of final metrics."""

import csv
import subprocess

from conftest import PYTHON, ROOT


def test_multirun_writes_one_folder_per_run_and_a_summary(tmp_path, subprocess_env):
    proc = subprocess.run([PYTHON, "-m", "siamtrack.cli.train", "-m", "experiment=tiny", "trainer.max_steps=1",
                           "optim.lr=0.01,0.001", f"hydra.sweep.dir={tmp_path}"], cwd=ROOT, env=subprocess_env,
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "sweep summary (2 runs" in proc.stdout
    for job in ("0", "1"):
        assert (tmp_path / job / ".hydra/config.yaml").is_file()
        assert (tmp_path / job / "checkpoints/step_00000001.pt").is_file()
    rows = list(csv.DictReader(open(tmp_path / "summary.csv")))
    assert sorted(r["overrides"].split()[-1] for r in rows) == ["optim.lr=0.001", "optim.lr=0.01"]
    assert all(float(r["peak_error_px"]) >= 0 for r in rows)
