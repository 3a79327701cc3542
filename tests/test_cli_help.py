"""Console scripts: ``--help`` on stdout listing each app's own config groups; config folder; extras."""

from __future__ import annotations

import importlib
import importlib.util
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import PYTHON, ROOT
from siamtrack.cli import entry_points
from siamtrack.cli._hydra import TRAIN_INSTALL, require_train_extra
from siamtrack.cli.data import main as data_main

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    tomllib = pytest.importorskip("tomli")

SCRIPTS = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["scripts"]
#: Apps composing configs/train.yaml: its groups are theirs. The others compose a config with no group, or
#: groups of their own (APP_GROUPS).
TRAIN_CONFIG_APPS = {"siamtrack-train", "siamtrack-bench", "siamtrack-data"}
TRAIN_GROUPS = ("model", "data", "optim", "schedule", "trainer", "experiment")
#: The runtime apps' own group: backend=<name> (configs/backend/).
APP_GROUPS = {"siamtrack-track": ("backend",), "siamtrack-eval": ("backend",), "siamtrack-trax": ("backend",)}
#: Apps with no Hydra config (argparse): their help lists their commands instead of config groups.
ARGPARSE_APPS = {"siamtrack-weights": ("list", "fetch", "path")}


def run_script(name: str, *args: str, monkeypatch, capsys) -> tuple[int, str, str]:
    """Call console script ``name``'s entry point in-process; ``(exit code, stdout, stderr)``."""
    module, _, attr = SCRIPTS[name].partition(":")
    monkeypatch.setattr(sys, "argv", [name, *args])
    with pytest.raises(SystemExit) as exited:
        getattr(importlib.import_module(module), attr)()
    out, err = capsys.readouterr()
    return exited.value.code or 0, out, err


def group_lines(groups=TRAIN_GROUPS) -> list[str]:
    """``group: a, b`` for ``groups`` (train.yaml's by default), options from the configs folder."""
    return [f"{g}: {', '.join(sorted(p.stem for p in (ROOT / 'configs' / g).glob('*.yaml')))}" for g in groups]


def test_every_app_is_a_console_script():
    assert set(SCRIPTS) == {f"siamtrack-{a}" for a in ("train", "export", "track", "eval", "bench", "data",
                                                       "import", "trax", "weights")}


@pytest.mark.parametrize("name", sorted(SCRIPTS))
def test_help_lists_the_apps_own_groups_on_stdout(name, monkeypatch, capsys):
    code, out, _ = run_script(name, "--help", monkeypatch=monkeypatch, capsys=capsys)
    assert code == 0
    assert name in out
    lines = out.splitlines()
    expected = group_lines()
    listed = [line for line in lines if line.split(":")[0] in TRAIN_GROUPS and "," in line]
    if name in TRAIN_CONFIG_APPS:
        start = lines.index(expected[0])
        assert lines[start:start + len(expected)] == expected
    elif name in ARGPARSE_APPS:
        usage = out.split("\n\n", 1)[0]
        assert all(command in usage for command in ARGPARSE_APPS[name]) and listed == []
    else:
        groups = out.split("== Configuration groups", 1)[1].split("== Config (", 1)[0]
        own = group_lines(APP_GROUPS.get(name, ()))
        if own:
            assert [line for line in groups.splitlines() if ":" in line] == own
        else:
            assert "composes no group" in groups
        assert listed == []  # train.yaml's model/data/optim/trainer are not this app's


@pytest.mark.parametrize("name", ["siamtrack-bench", "siamtrack-data"])
def test_subcommand_usage_error_goes_to_stderr(name, monkeypatch, capsys):
    code, out, err = run_script(name, monkeypatch=monkeypatch, capsys=capsys)
    assert (code, out) == (2, "")
    assert err.startswith(f"usage: {name} <command>")


def test_subcommand_help_shows_the_composed_config(monkeypatch, capsys):
    code, out, _ = run_script("siamtrack-data", "preview", "--help", "model=siamrpn", monkeypatch=monkeypatch,
                              capsys=capsys)
    assert code == 0
    assert "== Configuration groups of siamtrack-data preview" in out
    assert "siamtrack.models.siamrpn.SiamRPN" in out  # the override was composed


def test_an_app_run_in_process_leaves_siamtrack_loggers_enabled(monkeypatch, capsys, caplog):
    # Hydra's hydra_logging=disabled config disables every logger that exists when it runs: siamtrack-data
    # used it, and the data sources' start-up summaries of any later run in the process went nowhere.
    from siamtrack.data.pairs import log as pairs_log

    code, _, _ = run_script("siamtrack-data", "preview", "--help", monkeypatch=monkeypatch, capsys=capsys)
    assert code == 0 and not pairs_log.disabled
    pairs_log.info("still heard")
    assert "still heard" in caplog.text


def test_relative_config_dir_is_taken_from_the_current_directory(tmp_path, subprocess_env):
    shutil.copytree(ROOT / "configs", tmp_path / "mine")
    track = tmp_path / "mine" / "track.yaml"
    track.write_text(track.read_text().replace("threads: null ", "threads: 7 ", 1))
    env = dict(subprocess_env, SIAMTRACK_CONFIG_DIR="mine")
    proc = subprocess.run([PYTHON, "-m", "siamtrack.cli.track", "--cfg", "job", "bundle=b", "input=i"], cwd=tmp_path,
                          env=env, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert "\nthreads: 7\n" in proc.stdout


def test_train_apps_name_the_extra_when_torch_is_missing(monkeypatch):
    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "torch" else real(name, *a))
    with pytest.raises(SystemExit, match=r"^siamtrack-x needs the train extra \(torch not installed\): pip install"):
        require_train_extra("siamtrack-x")
    monkeypatch.setattr(sys, "argv", ["siamtrack-data", "photos"])
    with pytest.raises(SystemExit, match=r"^siamtrack-data photos needs the train extra"):
        data_main()
    for app in (entry_points.train, entry_points.import_weights, entry_points.bench):
        with pytest.raises(SystemExit) as exited:
            app()
        assert str(exited.value).endswith(TRAIN_INSTALL)
    # siamtrack-export re-tunes bundles without torch (test_export.py); only its checkpoint path needs the extra.
    monkeypatch.setattr(sys, "argv", ["siamtrack-export", "checkpoint=x.pt", "output=never"])
    with pytest.raises(SystemExit, match=r"^siamtrack-export checkpoint=\.\.\. needs the train extra") as exited:
        importlib.import_module(SCRIPTS["siamtrack-export"].partition(":")[0]).main()
    assert str(exited.value).endswith(TRAIN_INSTALL)
