"""Extending siamtrack from a package of one's own (issue 37), with siamtrack untouched.

A temporary package outside the checkout holds one Python file and one YAML for each of a backbone family, a
dataset reader, a training hook and a runtime backend. Through the console apps (``plugins=[...]``,
``hydra.searchpath=[file://...]``) it trains 2 steps on the reader's data, exports (refused without
``plugins=``, naming the plugin), tracks with no plugin and with the plugin's backend, and evaluates on the
reader. The units below check the trust rules on their own.
"""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import textwrap
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

from conftest import PYTHON, ROOT, compose_train
from siamtrack.data.sequences import render_sequence
from siamtrack.engine.build import build_trainer
from siamtrack.engine.settings import ConfigError
from siamtrack.plugins import (PluginError, check_required_plugins, is_trusted_target, load_plugins, plugin_for,
                               plugins_of_modules)

PACKAGE = "st37plug"  # unusual on purpose: the name is global to every process that imports it

FILES = {
    # ---- a backbone family: the backbone (a Backbone subclass is a network part by being one) + its model YAML
    f"{PACKAGE}/tiny3.py": '''
        """Three convolutions, stride 4: the smallest backbone a family can have."""
        import torch
        from torch import nn

        from siamtrack.models.backbones import Backbone, FeatureInfo


        class Tiny3(Backbone):
            def __init__(self, channels: int = 8):
                super().__init__()
                self.conv1 = nn.Conv2d(3, channels, 3, 2)
                self.conv2 = nn.Conv2d(channels, channels, 3, 2)
                self.conv3 = nn.Conv2d(channels, channels, 3, 1)
                self.feature_info = [FeatureInfo("conv3", channels, 4)]

            def forward(self, x):
                return self.conv3(torch.relu(self.conv2(torch.relu(self.conv1(x / 255.0)))))

            def forward_intermediates(self, x, layers):
                return {"conv3": self.forward(x)}
        ''',
    "conf/model/tiny3.yaml": f'''
        family: tiny3
        net:
          _target_: siamtrack.models.siamfc.SiamFC
          backbone:
            _target_: {PACKAGE}.tiny3.Tiny3
            channels: 8
          head:
            _target_: siamtrack.models.heads.XCorr
            out_scale: 0.1
            learn_bias: true
        task:
          _target_: siamtrack.engine.tasks.scoremap.ScoreMapTask
          _partial_: true
          radius: 16.0
          family: ${{model.family}}
        input: {{layout: NCHW, colour_order: BGR, range: [0, 255], mean: [0.0, 0.0, 0.0], std: [1.0, 1.0, 1.0]}}
        tracker: {{scale_num: 3, scale_step: 1.0375, scale_penalty: 0.9745, scale_lr: 0.59, window_influence: 0.176,
                  response_up: 16}}
        ''',
    # ---- a dataset reader + the data config that trains on it
    f"{PACKAGE}/squares.py": '''
        """Clips on disk: <root>/<clip>/*.png and boxes.txt (one x,y,w,h line per frame)."""
        from pathlib import Path

        import numpy as np

        from siamtrack.data.registry import register_reader
        from siamtrack.data.sequence import Sequence
        from siamtrack.image_files import list_image_files


        @register_reader("squares", root_help="<clip>/*.png + boxes.txt folders")
        def load_squares(root, report=None):
            """One track per clip folder."""
            clips = [Sequence(d.name, np.loadtxt(d / "boxes.txt", delimiter=",", ndmin=2),
                              frame_paths=[str(p) for p in list_image_files(d)])
                     for d in sorted(Path(root).iterdir()) if d.is_dir()]
            report.sequences += len(clips)
            report.frames += sum(len(c) for c in clips)
            return clips
        ''',
    "conf/data/squares.yaml": '''
        defaults:
          - _base/tracking@_here_
          - _base/val_synthetic@val
          - _self_
        train:
          layout: squares
        ''',
    # ---- a training hook + the trainer config that adds it
    f"{PACKAGE}/counting_hook.py": '''
        """Counts the steps it saw; the count is checkpointed under the hook's name."""
        from siamtrack.engine.hooks import Hook


        class CountSteps(Hook):
            def __init__(self):
                self.count = 0

            def after_step(self):
                self.count += 1

            def state_dict(self):
                return {"count": self.count}

            def load_state_dict(self, state):
                self.count = int(state["count"])
        ''',
    "conf/trainer/counted.yaml": f'''
        defaults:
          - default
          - _self_
        hooks:
          - _target_: {PACKAGE}.counting_hook.CountSteps
        ''',
    # ---- a runtime backend + its options YAML
    f"{PACKAGE}/counting_backend.py": '''
        """onnxruntime, writing one line per search call into ``log``."""
        from pathlib import Path

        from siamtrack.runtime.backends import register_backend
        from siamtrack.runtime.backends.onnxruntime import OrtBackend


        @register_backend("counting")
        class CountingBackend(OrtBackend):
            def __init__(self, bundle_dir, meta, log=None, threads=None, providers=None):
                super().__init__(bundle_dir, meta, providers=providers, threads=threads)
                self.log = Path(log) if log else None

            def search(self, crops, template_outputs):
                if self.log is not None:
                    with self.log.open("a") as f:
                        f.write(f"{len(crops)}\\n")
                return super().search(crops, template_outputs)
        ''',
    "conf/backend/counting.yaml": '''
        name: counting
        log: null
        ''',
}


def write_package(root: Path) -> Path:
    """The plugin package (a namespace package: no __init__.py needed) and its conf/ folder under ``root``."""
    for name, text in FILES.items():
        path = root / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(textwrap.dedent(text).lstrip())
    return root


def write_clips(root: Path, clips: int = 2, length: int = 8) -> Path:
    """The reader's data: ``clips`` synthetic clips as PNG frames and boxes.txt."""
    for index in range(clips):
        seq = render_sequence(seed=3, index=index, length=length)
        folder = root / f"clip{index}"
        folder.mkdir(parents=True)
        for i in range(len(seq)):
            cv2.imwrite(str(folder / f"{i:03d}.png"), seq.frame(i))
        np.savetxt(folder / "boxes.txt", seq.boxes, fmt="%.3f", delimiter=",")
    return root


def checkout_digest() -> dict[str, str]:
    """sha256 of every file under siamtrack/ and configs/: the run must leave them all as they were."""
    files = [p for folder in ("siamtrack", "configs") for p in sorted((ROOT / folder).rglob("*"))
             if p.is_file() and "__pycache__" not in p.parts]
    return {str(p.relative_to(ROOT)): hashlib.sha256(p.read_bytes()).hexdigest() for p in files}


@pytest.fixture(scope="module")
def outside(tmp_path_factory):
    root = tmp_path_factory.mktemp("outside")
    assert not root.resolve().is_relative_to(ROOT.resolve()), "the package must live outside the checkout"
    write_package(root / "pkg")
    write_clips(root / "clips")
    env = {**os.environ, "OMP_NUM_THREADS": "1", "HYDRA_FULL_ERROR": "0",
           "PYTHONPATH": os.pathsep.join([str(ROOT), str(root / "pkg")])}
    return root, env


def app(name: str, env: dict, *overrides: str) -> subprocess.CompletedProcess:
    return subprocess.run([PYTHON, "-m", f"siamtrack.cli.{name}", *overrides], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=600)


def test_a_package_outside_trains_exports_tracks_and_evaluates_with_siamtrack_untouched(outside):
    root, env = outside
    before = checkout_digest()
    plugin, search = f"plugins=[{PACKAGE}]", f"hydra.searchpath=[file://{root / 'pkg' / 'conf'}]"

    # train 2 steps: the plugin's family, on the plugin's reader, with the plugin's hook
    run = root / "run"
    train = app("train", env, plugin, search, "model=tiny3", "data=squares", f"data.root={root / 'clips'}",
                "trainer=counted", "trainer.max_steps=2", "trainer.batch_size=2", "trainer.num_workers=0",
                "trainer.val_every=0", "trainer.ckpt_every=0", "trainer.images_every=0", "trainer.progress=false",
                "trainer.device=cpu", "trainer.threads=1", "data.train.length=8", "data.val.length=2",
                f"hydra.run.dir={run}")
    assert train.returncode == 0, train.stderr
    checkpoint = run / "checkpoints" / "step_00000002.pt"
    stored = torch.load(checkpoint, weights_only=True)
    assert stored["family"] == "tiny3" and stored["plugins"] == [PACKAGE]
    assert stored["hooks"]["CountSteps"] == {"count": 2}  # the hook's state, under its name
    assert "clip0" not in train.stderr and "squares:" in train.stdout  # pairs came from the reader

    # export without plugins= is refused, naming the plugin; nothing is imported because the file names it
    refused = app("export", env, f"checkpoint={checkpoint}", f"output={root / 'refused'}")
    assert refused.returncode == 1 and "Traceback" not in refused.stderr
    assert f"needs plugin(s) {PACKAGE}" in refused.stderr and f"plugins=[{PACKAGE}]" in refused.stderr
    assert not (root / "refused").exists()

    bundle = root / "bundle"
    export = app("export", env, plugin, f"checkpoint={checkpoint}", f"output={bundle}")
    assert export.returncode == 0, export.stderr
    meta = json.loads((bundle / "bundle.json").read_text())
    assert meta["family"] == "tiny3" and meta["head"]["type"] == "score_map" and meta["source"]["plugins"] == [PACKAGE]
    assert "parity" in export.stdout.lower()

    # the bundle tracks with no plugin at all, and with the plugin's backend (asked for by name)
    box = ",".join(f"{v:g}" for v in np.loadtxt(root / "clips/clip0/boxes.txt", delimiter=",")[0])
    common = [f"bundle={bundle}", f"input={root / 'clips/clip0'}", f"box=[{box}]", "show_progress=false", "threads=1"]
    plain = app("track", env, *common, f"output={root / 'track'}")
    assert plain.returncode == 0, plain.stderr
    log = root / "searches.txt"
    counted = app("track", env, plugin, search, *common, "backend=counting", f"backend.log={log}",
                  f"output={root / 'track_counting'}")
    assert counted.returncode == 0, counted.stderr
    assert log.read_text().split() == ["3"] * 7  # one 3-scale search per frame after the first
    np.testing.assert_array_equal(np.loadtxt(root / "track/boxes.txt", delimiter=","),
                                  np.loadtxt(root / "track_counting/boxes.txt", delimiter=","))

    # evaluate on the reader, by name
    evaluated = app("eval", env, plugin, f"bundle={bundle}", "benchmark=squares", f"root={root / 'clips'}",
                    "baselines=[ncc]", "protocols=[ope]", "progress=false", f"hydra.run.dir={root / 'eval'}")
    assert evaluated.returncode == 0, evaluated.stderr
    results = json.loads((root / "eval/results.json").read_text())["trackers"]
    assert "benchmark squares: 2 sequences, 16 frames" in evaluated.stdout
    assert set(results) == {"bundle", "ncc"} and results["bundle"]["info"]["family"] == "tiny3"
    assert [s["name"] for s in results["bundle"]["sequences"]] == ["clip0", "clip1"]

    assert checkout_digest() == before  # siamtrack untouched


# ------------------------------------------------------------------ the rules, one by one
def test_load_plugins_names_what_cannot_be_imported_and_what_to_do():
    with pytest.raises(PluginError, match=r"plugins=\[no_such_plugin_37\]: importing no_such_plugin_37 failed "
                                          r"\(ModuleNotFoundError: .*\); put the folder holding no_such_plugin_37 on"
                                          r" PYTHONPATH"):
        load_plugins(["no_such_plugin_37"])
    with pytest.raises(PluginError, match=r"'not a/module' is not a module name"):
        load_plugins(["not a/module"])
    with pytest.raises(PluginError, match=r"must be a list of module names"):
        load_plugins(3)
    assert load_plugins(None) == [] and load_plugins("siamtrack.models") == ["siamtrack.models"]  # own: known


def test_a_loaded_package_is_imported_whole_and_its_targets_are_trusted(tmp_path, monkeypatch):
    (tmp_path / "st37whole" / "deep").mkdir(parents=True)
    (tmp_path / "st37whole" / "__init__.py").write_text("")
    (tmp_path / "st37whole" / "deep" / "__init__.py").write_text("")
    (tmp_path / "st37whole" / "deep" / "part.py").write_text("LOADED = True\n")
    (tmp_path / "st37whole" / "__main__.py").write_text("raise SystemExit('never run')\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    assert not is_trusted_target("st37whole.deep.part.Thing")
    load_plugins(["st37whole"])
    import sys

    assert sys.modules["st37whole.deep.part"].LOADED and "st37whole.__main__" not in sys.modules
    assert is_trusted_target("st37whole.deep.part.Thing") and is_trusted_target("siamtrack.models.siamfc.SiamFC")
    assert not is_trusted_target("st37wholesale.Thing") and not is_trusted_target("builtins.open")
    assert plugin_for("st37whole.deep.part") == "st37whole"
    assert plugins_of_modules(["siamtrack.models.heads", "st37whole.deep.part", "elsewhere.mod"]) == [
        "st37whole", "elsewhere.mod"]
    assert check_required_plugins(["st37whole.deep"], "checkpoint x.pt") == ["st37whole.deep"]  # inside a loaded one
    with pytest.raises(PluginError, match=r"checkpoint x\.pt needs plugin\(s\) st37other, st37more .*name them on "
                                          r"the command line: plugins=\[st37other,st37more\]"):
        check_required_plugins(["st37other", "st37more"], "checkpoint x.pt")
    with pytest.raises(PluginError, match=r"checkpoint x\.pt: its plugins entry: 'os; rm' is not a module name"):
        check_required_plugins(["os; rm"], "checkpoint x.pt")


def test_a_net_target_outside_the_registry_is_refused_before_training(tmp_path):
    with pytest.raises(ConfigError, match=r"model\.net\.backbone\._target_='elsewhere\.Net' is neither siamtrack's "
                                          r"nor a plugin's: name its package on the command line, "
                                          r"plugins=\[elsewhere\]"):
        build_trainer(compose_train("model.net.backbone._target_=elsewhere.Net"), tmp_path)
    with pytest.raises(ConfigError, match=r"model\.net\.head\._target_='siamtrack\.models\.heads\.xcorr' is not a "
                                          r"network part: siamtrack-export rebuilds networks from registered parts"):
        build_trainer(compose_train("model.net.head._target_=siamtrack.models.heads.xcorr"), tmp_path)
    assert not (tmp_path / "checkpoints").exists()


def test_a_checkpoint_records_no_plugin_for_siamtrack_s_own_parts(tmp_path):
    trainer = build_trainer(compose_train("trainer.max_steps=1", "data.val=null"), tmp_path)
    assert trainer.plugins == [] and trainer.state()["plugins"] == []
