"""scripts/learning_curve.py end to end on a tiny budget, and the provenance it relies on."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

SCRIPTS = Path(__file__).resolve().parents[1] / "scripts"


@pytest.fixture()
def curve_module(monkeypatch):
    monkeypatch.syspath_prepend(str(SCRIPTS))
    import demo
    import learning_curve

    # Two short clips per benchmark and NCC only, so the test takes seconds; the code path is the real one.
    monkeypatch.setitem(demo.BENCHMARKS, "synthetic", dict(seed=5, num_sequences=2, length=8))
    monkeypatch.setitem(demo.BENCHMARKS, "photos", dict(split="val", seed=5, num_sequences=2, length=8))
    monkeypatch.delitem(demo.BENCHMARKS, "realvideo")  # decoded camera footage: minutes, not seconds
    monkeypatch.delitem(demo.BASELINES, "mil")
    return learning_curve


def run(module, monkeypatch, out: Path, *extra: str) -> dict:
    monkeypatch.setattr(sys, "argv", ["learning_curve.py", "--seeds", "0", "--points", "2", "--out", str(out),
                                      *extra, "--", "trainer.max_steps=4", "data.search_size=191",
                                      "trainer.batch_size=2", "trainer.num_workers=0"])
    module.main()
    return json.loads((out / "curve.json").read_text())


def test_curve_points_minutes_provenance_and_reuse(curve_module, monkeypatch, tmp_path):
    result = run(curve_module, monkeypatch, tmp_path)
    points = result["curve"]["0"]
    assert [p["step"] for p in points] == [2, 4]
    assert 0 < points[0]["minutes"] < points[1]["minutes"]
    assert all(len(p["auc"][b]) == 2 and all(0 <= a <= 1 for a in p["auc"][b])
               for p in points for b in ("synthetic", "photos"))
    assert set(result["baselines"]["photos"]) == {"ncc template matching"}
    assert (tmp_path / "curve.png").stat().st_size > 0
    table = (tmp_path / "curve.md").read_text()
    assert "| 2 | 4 |" in table and "ncc template matching" in table

    # bundle.json records where the weights came from (plain data copied from the checkpoint)
    source = json.loads((tmp_path / "bundles" / "seed0_step_00000004" / "bundle.json").read_text())["source"]
    assert source["step"] == 4 and source["seed"] == 0 and source["family"] == "siamfc_mobilenetv2"
    assert source["train_seconds"] == pytest.approx(points[1]["minutes"] * 60, abs=0.1)
    assert source["config"]["trainer"]["max_steps"] == 4
    assert source["data"]["search_size"] == 191  # trained on 191 px crops, tracking at 255 as siamtrack-export
    assert json.loads((tmp_path / "bundles" / "seed0_step_00000004" / "bundle.json").read_text()
                      )["geometry"]["search_size"] == 255
    assert source["command"].endswith("trainer.num_workers=0 seed=0")
    assert source["commit"] == "unknown" or len(source["commit"].split("+")[0]) == 40

    # --reuse keeps the runs, bundles and scores already there
    ckpt = tmp_path / "runs" / "seed0" / "checkpoints" / "step_00000004.pt"
    before = ckpt.stat().st_mtime_ns
    again = run(curve_module, monkeypatch, tmp_path, "--reuse")
    assert ckpt.stat().st_mtime_ns == before
    assert [p["step"] for p in again["curve"]["0"]] == [2, 4]


def test_source_commit_names_only_siamtrack_own_checkout(monkeypatch, tmp_path):
    import subprocess

    import siamtrack
    from siamtrack.engine import provenance

    def commit_for(package_file):
        monkeypatch.setattr(siamtrack, "__file__", str(package_file))
        provenance.source_commit.cache_clear()
        try:
            return provenance.source_commit()
        finally:
            provenance.source_commit.cache_clear()

    repo = tmp_path / "repo"
    (repo / "siamtrack").mkdir(parents=True)
    (repo / "siamtrack" / "__init__.py").write_text("")
    git = ["git", "-C", str(repo), "-c", "user.name=t", "-c", "user.email=t@t"]
    subprocess.run([*git, "init", "-q"], check=True)
    subprocess.run([*git, "add", "-A"], check=True)
    subprocess.run([*git, "commit", "-qm", "x"], check=True)
    head = subprocess.run([*git, "rev-parse", "HEAD"], capture_output=True, text=True, check=True).stdout.strip()
    assert commit_for(repo / "siamtrack" / "__init__.py") == head
    # a wheel installed in a venv that lives inside some other repository is not that repository's commit
    site = repo / "venv" / "lib" / "site-packages" / "siamtrack"
    site.mkdir(parents=True)
    assert commit_for(site / "__init__.py") == "unknown"
    assert commit_for(tmp_path / "elsewhere" / "siamtrack" / "__init__.py") == "unknown"
