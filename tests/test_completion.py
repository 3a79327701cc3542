"""Shell completion: every Hydra app installs Hydra's; siamtrack-bench and -data complete their commands first."""

from __future__ import annotations

import importlib
import sys

import pytest

from conftest import ROOT
from test_cli_help import SCRIPTS

#: Apps that are not Hydra apps and have no completion (docs/install.md says so).
WITHOUT_COMPLETION = {"siamtrack-weights"}


def call(name: str, *args: str, monkeypatch, capsys, line: str | None = None) -> str:
    """Run console script ``name`` in-process with ``args``; its stdout (it must not fail)."""
    module, _, attr = SCRIPTS[name].partition(":")
    monkeypatch.setattr(sys, "argv", [name, *args])
    if line is not None:
        monkeypatch.setenv("COMP_LINE", line)
    try:
        getattr(importlib.import_module(module), attr)()
    except SystemExit as exited:
        assert not exited.code, capsys.readouterr()
    return capsys.readouterr().out


@pytest.mark.parametrize("name", sorted(set(SCRIPTS) - WITHOUT_COMPLETION))
@pytest.mark.parametrize("shell", ["bash", "fish"])
def test_every_app_installs_shell_completion(name, shell, monkeypatch, capsys):
    out = call(name, "-sc", f"install={shell}", monkeypatch=monkeypatch, capsys=capsys)
    if shell == "bash":  # zsh takes the same script
        assert out.rstrip().endswith(f"complete -o nospace -o default -F hydra_bash_completion {name}")
    else:
        assert f"complete -c {name} -x -a '(hydra_fish_completion)'" in out


@pytest.mark.parametrize("line, expected", [
    ("siamtrack-data ", ["fetch", "list", "photos", "preview"]),
    ("siamtrack-data pr", ["preview"]),
    ("siamtrack-data preview ro", ["rows="]),
    ("siamtrack-data preview rows=3 mod", ["model.", "model="]),  # own keys set before do not confuse Hydra
    ("siamtrack-bench runtime thr", ["threads="]),
    ("siamtrack-bench train model=", sorted(f"model={p.stem}" for p in (ROOT / "configs" / "model").glob("*.yaml"))),
    ("siamtrack-bench nope ", []),
])
def test_subcommand_apps_complete_the_command_its_keys_and_the_train_config(line, expected, monkeypatch, capsys):
    name = line.split()[0]
    out = call(name, "-sc", "query=bash", monkeypatch=monkeypatch, capsys=capsys, line=line)
    assert sorted(out.split()) == expected
