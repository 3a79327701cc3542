"""The Makefile runs what exists: its scripts are in the tree and ``make bench`` runs ``siamtrack-bench runtime``."""

from __future__ import annotations

import re
import shutil
import subprocess

import pytest

from conftest import ROOT

pytestmark = pytest.mark.skipif(shutil.which("make") is None, reason="no make on this machine")


def dry_run(*args: str) -> str:
    """``make -n`` (print the commands, run none) in the repository."""
    proc = subprocess.run(["make", "-n", *args], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    return proc.stdout


def test_every_script_the_makefile_runs_exists():
    scripts = set(re.findall(r"scripts/[\w./-]+", (ROOT / "Makefile").read_text()))
    assert scripts and not [s for s in sorted(scripts) if not (ROOT / s).is_file()]


def test_make_bench_benches_the_given_bundle_or_exports_a_tiny_one():
    assert "-m siamtrack.cli.bench runtime bundle=exported/x" in dry_run("bench", "BUNDLE=exported/x")
    tiny = dry_run("bench", "BUNDLE=exported/bench_tiny")  # what a fresh clone without exported/demo runs
    assert "siamtrack.cli.train experiment=tiny" in tiny and "siamtrack.cli.export checkpoint=" in tiny
    assert "-m siamtrack.cli.bench runtime bundle=exported/bench_tiny" in tiny


def test_make_clean_keeps_every_bundle_git_tracks_and_removes_generated_ones(tmp_path):
    shutil.copy(ROOT / "Makefile", tmp_path / "Makefile")
    for bundle in ("shipped", "shipped_s1"):
        (tmp_path / "exported" / bundle).mkdir(parents=True)
        (tmp_path / "exported" / bundle / "bundle.json").write_text("{}")
    git = ["git", "-c", "user.name=t", "-c", "user.email=t@t"]
    subprocess.run([*git, "init", "-q"], cwd=tmp_path, check=True)
    subprocess.run([*git, "add", "Makefile", "exported"], cwd=tmp_path, check=True)
    subprocess.run([*git, "commit", "-qm", "bundles"], cwd=tmp_path, check=True)
    for generated in ("exported/demo/bundle.json", "exported/bench_tiny/search.onnx", "runs/demo/x.pt"):
        (tmp_path / generated).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / generated).write_text("generated")
    subprocess.run(["make", "clean"], cwd=tmp_path, check=True, capture_output=True, timeout=60)
    assert sorted(p.name for p in (tmp_path / "exported").iterdir()) == ["shipped", "shipped_s1"]
    assert not (tmp_path / "runs").exists()
