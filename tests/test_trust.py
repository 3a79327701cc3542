"""Issue 26's probes: loaded data never runs code, skip never poisons, exports never destroy, runs are owned.

Each test reproduces one probe of a hostile or careless user: a plain-data
checkpoint whose stored network tree names a callable, a NaN batch under
``trainer.nonfinite=skip``, an all-NaN export into a folder holding a good
bundle, two processes on one run folder, coerced ``bundle.json`` values, bad
settings, a truncated JPEG and a frame of another size.
"""

from __future__ import annotations

import ast
import copy
import json
import math
import re
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch
from hydra.utils import instantiate
from omegaconf import OmegaConf

from conftest import PYTHON, ROOT, compose_train
from siamtrack.engine.build import build_trainer
from siamtrack.engine.checkpoint import CheckpointError, find_latest, load_checkpoint, save_checkpoint
from siamtrack.engine.run_lock import LOCK_FILE, RunLockError
from siamtrack.engine.trainer import ConfigError
from siamtrack.export.bundle_from_checkpoint import export_checkpoint, spec_from_config, synthetic_pair
from siamtrack.export.model_io import load_model, network_from_config
from siamtrack.export.onnx_export import export_bundle
from siamtrack.export.parity import ParityError, _compare
from siamtrack.export.staging import staged_bundle
from siamtrack.models.registry import UnsafeConfigError, build_network
from siamtrack.runtime import BundleError, load_bundle_meta, load_tracker, sha256_file
from siamtrack.runtime.siamrpn import RPNParams, SiamRPNTracker
from siamtrack.runtime.video import FrameError, FrameReader, _jpeg_complete
from test_runtime_bundle import make_square_clip, make_toy_bundle
from test_siamrpn import FakeRPN, rpn_meta

PRECIOUS = "precious results\n"


# ------------------------------------------------------------------ helpers
def tensors(node, prefix=""):
    """Every tensor of a nested payload, by dotted name (a walk of its own, not the code under test)."""
    if isinstance(node, torch.Tensor):
        yield prefix, node
    elif isinstance(node, dict):
        for k, v in node.items():
            yield from tensors(v, f"{prefix}.{k}")
    elif isinstance(node, (list, tuple)):
        for i, v in enumerate(node):
            yield from tensors(v, f"{prefix}.{i}")


def folder_bytes(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir()) if p.is_file()}


class _OpensOnUnpickle:
    """Pickles to ``open(path, "w")``: loading it with ``weights_only=False`` creates ``path``."""

    def __init__(self, path: str):
        self.path = path

    def __reduce__(self):
        return (open, (self.path, "w"))


@pytest.fixture(scope="module")
def run_config() -> dict:
    """A real resolved run config (experiment=tiny SiamFC), as checkpoints store it."""
    return OmegaConf.to_container(compose_train("data.val=null"), resolve=True)


class Victims:
    """A file holding results, two files that must never appear, and a pickle that would create one."""

    def __init__(self, root: Path):
        self.victim = root / "victim.txt"          # builtins.open(..., "w") would truncate it
        self.victim.write_text(PRECIOUS)
        self.saved = root / "savetxt_marker"       # numpy.savetxt would write it
        self.unpickled = root / "unpickle_marker"  # torch.load(weights_only=False) of evil.pkl would create it
        self.evil = root / "evil.pkl"
        torch.save(_OpensOnUnpickle(str(self.unpickled)), self.evil)

    def untouched(self) -> bool:
        return self.victim.read_text() == PRECIOUS and not self.saved.exists() and not self.unpickled.exists()


@pytest.fixture
def victims(tmp_path) -> Victims:
    return Victims(tmp_path)


def hostile_net(kind: str, run_config: dict, v: Victims) -> tuple[dict, str]:
    """A stored ``model.net`` tree of the given kind, and the key path the refusal must name."""
    net = copy.deepcopy(run_config["model"]["net"])
    opener = {"_target_": "builtins.open", "file": str(v.victim), "mode": "w"}
    saver = {"_target_": "numpy.savetxt", "fname": str(v.saved), "X": [1.0, 2.0]}
    loader = {"_target_": "torch.load", "f": str(v.evil), "weights_only": False}
    if kind == "open":  # nested, where a check of the root alone would not look
        net["backbone"] = opener
        return net, "model.net.backbone._target_"
    if kind == "savetxt":
        return saver, "model.net._target_"
    if kind == "torch_load":
        return loader, "model.net._target_"
    if kind == "prefix":  # inside "siamtrack." by prefix, torch.load through a module attribute
        return {**loader, "_target_": "siamtrack.models.siamfc.torch.load"}, "model.net._target_"
    if kind == "all":  # all three at once: Hydra builds the children before it fails on the parent
        net["backbone"], net["head"], net["extra"] = opener, saver, loader
        return net, "model.net.backbone._target_"
    if kind == "args":
        net["head"]["_args_"] = [1]
        return net, "model.net.head._args_"
    if kind == "tensor":
        net["backbone"]["width"] = torch.tensor(0.125)
        return net, "model.net.backbone.width"
    raise AssertionError(kind)


def hostile_checkpoint(path: Path, net: dict, run_config: dict, base: dict | None = None) -> Path:
    """A checkpoint that passes ``torch.load(weights_only=True)``, with ``net`` as its stored network."""
    payload = copy.deepcopy(base) if base is not None else {"step": 0, "modules": {"model": {}}}
    payload["config"] = copy.deepcopy(run_config)
    payload["config"]["model"]["net"] = net
    torch.save(payload, path)
    torch.load(path, weights_only=True)  # plain data: the old loader accepted it
    return path


LIVE = ["open", "savetxt", "torch_load", "prefix", "all"]


# ------------------------------------------------ 1. loaded data never runs code
@pytest.mark.parametrize("path", sorted((ROOT / "configs/model").glob("*.yaml")), ids=lambda p: p.stem)
def test_every_model_config_builds_through_the_registry_like_hydra(path):
    cfg = compose_train(f"model={path.stem}")
    if cfg.model.net.get("backbone", {}).get("pretrained"):  # experiment=tiny's width has no pretrained weights
        cfg = compose_train(f"model={path.stem}", "model.net.backbone.pretrained=null")
    tree = OmegaConf.to_container(cfg.model.net, resolve=True)
    torch.manual_seed(0)
    ours = build_network(tree, f"configs/model/{path.name}").state_dict()
    torch.manual_seed(0)
    hydra = instantiate(cfg.model.net).state_dict()
    assert ours.keys() == hydra.keys()
    assert all(torch.equal(ours[k], hydra[k]) for k in ours)  # same parts, same order, same initial weights


def test_a_stored_tree_never_loads_the_pretrained_file_it_names(tmp_path):
    """The checkpoint's weights replace the network's, and a stored tree must not make siamtrack read a file."""
    victim = tmp_path / "weights.pt"
    victim.write_bytes(b"never read")
    cfg = compose_train("model=siamfc_mobilenetv2", f"model.net.backbone.pretrained={victim}")
    tree = OmegaConf.to_container(cfg.model.net, resolve=True)
    net = build_network(tree, "a checkpoint")
    assert net.backbone.pretrained is None
    with pytest.raises(Exception, match="cannot be read with torch.load"):  # Hydra (the user's own config) does read it
        instantiate(cfg.model.net)


def test_registered_names_are_the_real_dotted_paths_of_the_parts():
    from siamtrack.models.registry import NETWORK_PARTS, network_part

    for name in NETWORK_PARTS:
        part = network_part(name)
        assert f"{part.__module__}.{part.__qualname__}" == name


@pytest.mark.parametrize("kind", LIVE)
def test_the_hostile_trees_do_run_code_under_hydra_instantiate(kind, run_config, victims):
    # The control: each probe is real, so the refusals below are not vacuous.
    net, _ = hostile_net(kind, run_config, victims)
    try:
        instantiate(OmegaConf.create(net))
    except Exception:
        pass  # SiamFC(backbone=<file>, ...) fails, after the children already ran
    assert not victims.untouched()
    if kind == "all":
        assert victims.victim.read_text() == "" and victims.saved.exists() and victims.unpickled.exists()


@pytest.mark.parametrize("kind", [*LIVE, "args", "tensor"])
def test_load_model_refuses_a_hostile_tree_before_any_call(kind, run_config, victims, tmp_path):
    # load_model is the loading path of siamtrack-export and the compare scripts (see the scan below).
    net, key = hostile_net(kind, run_config, victims)
    ckpt = hostile_checkpoint(tmp_path / "hostile.pt", net, run_config)
    with pytest.raises(UnsafeConfigError, match=re.escape(key)) as err:
        load_model(ckpt)
    assert "hostile.pt" in str(err.value)
    assert victims.untouched()


def test_siamtrack_export_cli_refuses_a_hostile_checkpoint(run_config, victims, tmp_path, subprocess_env):
    ckpt = hostile_checkpoint(tmp_path / "hostile.pt", hostile_net("all", run_config, victims)[0], run_config)
    out = tmp_path / "bundle"
    proc = subprocess.run([PYTHON, "-m", "siamtrack.cli.export", f"checkpoint={ckpt}", f"output={out}"], cwd=ROOT,
                          env=subprocess_env, capture_output=True, text=True, timeout=300)
    assert proc.returncode != 0
    assert "model.net.backbone._target_" in proc.stderr and "hostile.pt" in proc.stderr
    assert "Traceback" not in proc.stderr
    assert victims.untouched() and not out.exists()


def test_bench_runtime_follows_no_recorded_checkpoint_and_refuses_a_hostile_given_one(run_config, victims, tmp_path,
                                                                                      capsys):
    from siamtrack.bench.runtime import bench_runtime

    ckpt = hostile_checkpoint(tmp_path / "hostile.pt", hostile_net("all", run_config, victims)[0], run_config)
    # A downloaded bundle whose bundle.json points at the hostile file: never loaded on its own.
    bundle = make_toy_bundle(tmp_path / "b", source={"checkpoint": str(ckpt), "checkpoint_sha256": "0" * 64})
    opts = {"bundle": str(bundle), "checkpoint": None, "threads": [1], "frames": 2, "rounds": 1, "clip_seed": 7,
            "frame_size": [96, 96], "torch": True, "profile": False, "out": None}
    record = bench_runtime(OmegaConf.create({"cli": opts}))
    assert [r["tracker"] for r in record["rows"]] == ["b (fp32 ort)"] and record["checkpoint"] is None
    assert "pass checkpoint=" in capsys.readouterr().out
    assert victims.untouched()
    # Given explicitly, it goes through the safe loader and is refused, naming file and key.
    with pytest.raises(SystemExit, match=r"hostile\.pt.*model\.net\.backbone\._target_"):
        bench_runtime(OmegaConf.create({"cli": {**opts, "checkpoint": str(ckpt)}}))
    assert victims.untouched()


def test_bench_runtime_reports_a_checkpoint_other_than_the_exported_one(good_checkpoint):
    from siamtrack.bench.runtime import _source_model

    model, path, note = _source_model({"checkpoint_sha256": "0" * 64}, str(good_checkpoint))
    assert model is not None and path == str(good_checkpoint)
    assert "the bundle was exported from 000000000000" in note
    assert _source_model({"checkpoint_sha256": sha256_file(good_checkpoint)}, str(good_checkpoint))[2] is None


def test_resume_and_init_from_a_hostile_checkpoint_load_tensors_only(run_config, victims, tmp_path, caplog):
    base = build_trainer(compose_train("trainer.max_steps=1", "data.val=null"), tmp_path / "base").state()
    net = hostile_net("all", run_config, victims)[0]
    ckpt = hostile_checkpoint(tmp_path / "hostile.pt", net, run_config, base=base)
    for setting, message in (("resume", "resumed from"), ("init_from", "initialised")):
        trainer = build_trainer(compose_train("trainer.max_steps=1", "data.val=null", f"trainer.{setting}={ckpt}"),
                                tmp_path / setting)
        assert trainer.fit()["step"] == 1
        assert message in caplog.text
        caplog.clear()
        assert victims.untouched()


def test_nothing_outside_the_train_apps_instantiates_configs():
    # Loaded configs go through the registry; Hydra instantiate is for the user's own composed config.
    paths = [*sorted((ROOT / "siamtrack/export").rglob("*.py")), ROOT / "siamtrack/bench/runtime.py",
             ROOT / "siamtrack/engine/checkpoint.py", ROOT / "siamtrack/engine/trainer.py",
             *sorted((ROOT / "scripts").glob("*.py"))]
    for path in paths:
        nodes = list(ast.walk(ast.parse(path.read_text())))
        names = {n.id for n in nodes if isinstance(n, ast.Name)} | {n.attr for n in nodes
                                                                    if isinstance(n, ast.Attribute)}
        assert "instantiate" not in names, path
    # The compare script that rebuilds a network from a checkpoint does it with load_model.
    source = (ROOT / "scripts/compare_rpn_siamfc.py").read_text()
    assert "from siamtrack.export.model_io import load_model" in source and "load_model(checkpoint)" in source


# ------------------------------------------------ 2. skip means nothing changed
class NaNAtStep(torch.utils.data.Dataset):
    """The items of step ``step`` come back NaN (in-process loading: calls arrive in step order)."""

    def __init__(self, base, step: int, batch_size: int):
        self.base, self.step, self.batch_size, self.calls = base, step, batch_size, 0

    def __len__(self):
        return len(self.base)

    def __getitem__(self, i):
        item = self.base[i]
        if self.calls // self.batch_size == self.step:
            item["exemplar"] = torch.full_like(item["exemplar"], float("nan"))
        self.calls += 1
        return item


class NoOpAt:
    """The task, except that step ``step`` does nothing (the schedule still advances)."""

    def __init__(self, task, step: int):
        self._task, self._step = task, step

    def __getattr__(self, name):
        return getattr(self._task, name)

    def train_step(self, batch, optimizers, autocast, backward, step):
        return {} if step == self._step else self._task.train_step(batch, optimizers, autocast, backward, step)


def test_a_skipped_nan_batch_leaves_no_trace(tmp_path):
    settings = ("trainer.max_steps=3", "trainer.ckpt_every=1", "data.val=null", "trainer.nonfinite=skip")
    skip = build_trainer(compose_train(*settings), tmp_path / "skip")
    skip.train_set = NaNAtStep(skip.train_set, step=1, batch_size=2)
    ref = build_trainer(compose_train(*settings), tmp_path / "ref")
    ref.train_set = NaNAtStep(ref.train_set, step=1, batch_size=2)
    ref.task = NoOpAt(ref.task, step=1)
    assert skip.fit()["skipped_steps"] == 1 and ref.fit()["skipped_steps"] == 0
    ckpts = sorted((tmp_path / "skip/checkpoints").glob("step_*.pt"))
    assert [p.name for p in ckpts] == ["step_00000001.pt", "step_00000002.pt", "step_00000003.pt"]
    for path in ckpts:
        for name, t in tensors(torch.load(path, weights_only=True)):
            assert not t.is_floating_point() or bool(torch.isfinite(t).all()), f"{path.name}{name}"
    final = torch.load(ckpts[-1], weights_only=True)
    expected = torch.load(tmp_path / "ref/checkpoints/step_00000003.pt", weights_only=True)
    assert any("running_mean" in k for k in final["modules"]["model"])  # BatchNorm is there to be poisoned
    for part in ("modules", "optimizers"):
        mine, theirs = dict(tensors(final[part])), dict(tensors(expected[part]))
        assert mine.keys() == theirs.keys() and all(torch.equal(mine[k], theirs[k]) for k in mine), part


def test_a_checkpoint_with_a_nonfinite_tensor_is_neither_written_nor_loaded(tmp_path, capsys):
    path = tmp_path / "checkpoints/step_00000002.pt"
    for payload, name in (
            ({"modules": {"model": {"bn.running_var": torch.tensor([1.0, float("nan")])}}, "config": {}},
             "modules.model.bn.running_var"),
            ({"modules": {"model": {}}, "optimizers": {"model": {"state": {0: {"momentum_buffer": torch.tensor(
                [float("inf")])}}}}, "config": {}}, "optimizers.model.state.0.momentum_buffer")):
        with pytest.raises(CheckpointError, match=re.escape(name) + ".*trainer.resume=auto"):
            save_checkpoint(path, payload)
        assert not path.exists() and not list(path.parent.glob("*.tmp"))
    # One written by an older siamtrack: refused by name, and resume=auto falls back past it.
    good = tmp_path / "checkpoints/step_00000001.pt"
    save_checkpoint(good, {"modules": {"model": {"w": torch.ones(2)}}, "config": {}})
    torch.save({"modules": {"model": {"w": torch.tensor([float("nan"), 0.0])}}, "config": {}}, path)
    with pytest.raises(CheckpointError, match=r"step_00000002\.pt is poisoned.*modules\.model\.w"):
        load_checkpoint(path)
    assert find_latest(tmp_path / "checkpoints") == good


# ------------------------------------------------ 3. exports never destroy a good bundle
@pytest.fixture(scope="module")
def good_checkpoint(tmp_path_factory, run_config) -> Path:
    torch.manual_seed(0)
    net = network_from_config(run_config, "test")
    path = tmp_path_factory.mktemp("ckpt") / "step_00000000.pt"
    return save_checkpoint(path, {"step": 0, "modules": {"model": net.state_dict()}, "config": run_config})


def test_failed_exports_leave_the_bundle_in_place_byte_identical(good_checkpoint, run_config, tmp_path):
    out = tmp_path / "bundle"
    # What export writes today (types straight from the Hydra configs: an int where a float is meant)
    # passes the runtime's strict reader.
    meta, _ = export_checkpoint(good_checkpoint, out, tracker_overrides={"window_influence": 0})
    assert load_bundle_meta(out) == meta and load_tracker(out).params.window_influence == 0.0
    before = folder_bytes(out)
    assert set(before) == {"bundle.json", "template.onnx", "search.onnx"}

    # An all-NaN checkpoint (as an older trainer could write): refused at load, naming a tensor.
    data = torch.load(good_checkpoint, weights_only=True)
    data["modules"]["model"] = {k: torch.full_like(v, float("nan")) if v.is_floating_point() else v
                                for k, v in data["modules"]["model"].items()}
    torch.save(data, tmp_path / "nan.pt")
    with pytest.raises(CheckpointError, match=r"poisoned.*modules\.model\."):
        export_checkpoint(tmp_path / "nan.pt", out)
    assert folder_bytes(out) == before

    # The same network handed to the exporter directly: NaN never passes parity ("NaN > tol" is false).
    nan_net = network_from_config(run_config, "test")
    nan_net.load_state_dict(data["modules"]["model"])
    spec = spec_from_config(run_config)
    with pytest.raises(ParityError, match=r"PyTorch output 'random#1 template kernel' holds \d+ non-finite"):
        export_bundle(nan_net, spec, out, real_pair=synthetic_pair(spec))
    assert folder_bytes(out) == before

    # A tracker override the runtime would refuse: checked by the runtime's own code before any write.
    with pytest.raises(BundleError, match=r"tracker\.window_influence=2 must be a number in \[0, 1\]"):
        export_checkpoint(good_checkpoint, out, tracker_overrides={"window_influence": 2})
    with pytest.raises(BundleError, match="window_influence"):
        export_checkpoint(good_checkpoint, tmp_path / "fresh", tracker_overrides={"window_influence": 2})
    assert folder_bytes(out) == before and not (tmp_path / "fresh").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bundle", "nan.pt"]  # no staging folder left
    load_tracker(out)  # still a verified, loadable bundle


def test_staging_publishes_only_on_success(tmp_path):
    out = make_toy_bundle(tmp_path / "bundle")
    before = folder_bytes(out)
    with pytest.raises(RuntimeError, match="late failure"):
        with staged_bundle(out) as stage:  # e.g. int8 quantization failing after the graphs were written
            (stage / "template.onnx").write_bytes(b"new")
            raise RuntimeError("late failure")
    assert folder_bytes(out) == before
    with staged_bundle(out) as stage:
        (stage / "template.onnx").write_bytes(b"new")
        (stage / "bundle.json").write_text("{}")
    assert folder_bytes(out) == {**before, "template.onnx": b"new", "bundle.json": b"{}"}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bundle"]


def test_parity_names_a_nonfinite_onnxruntime_output():
    with pytest.raises(ParityError, match="onnxruntime output 'random#1 search response N=3' holds 1 non-finite"):
        _compare("random#1 search response N=3", np.ones(4, np.float32), np.array([1, np.nan, 1, 1], np.float32))


# ------------------------------------------------ 4. run folders are owned
HOLD_LOCK = ("import sys, time\nfrom siamtrack.engine.run_lock import acquire_run_lock\n"
             "acquire_run_lock(sys.argv[1])\nprint('locked', flush=True)\ntime.sleep(300)\n")


def train_cli(monkeypatch, *args: str) -> int | str | None:
    """``siamtrack-train args...`` in this process (the console entry point, Hydra and all); its exit code."""
    from siamtrack.cli.train import main

    # Hydra's logging set-up would leave handlers on this process's root logger.
    monkeypatch.setattr(sys, "argv", ["siamtrack-train", *args, "hydra/job_logging=none", "hydra/hydra_logging=none"])
    with pytest.raises(SystemExit) as stopped:
        main()
    return stopped.value.code


def test_a_second_run_on_a_held_folder_fails_naming_the_first(tmp_path, subprocess_env, capsys, caplog,
                                                              monkeypatch):
    run = tmp_path / "run"
    (run / ".hydra").mkdir(parents=True)
    (run / ".hydra/config.yaml").write_text("first run\n")
    (run / "checkpoints").mkdir()
    (run / "checkpoints/step_00000002.pt").write_bytes(b"first run's weights")
    holder = subprocess.Popen([PYTHON, "-c", HOLD_LOCK, str(run)], cwd=ROOT, env=subprocess_env,
                              stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "locked"
        capsys.readouterr()
        assert train_cli(monkeypatch, "experiment=tiny", f"hydra.run.dir={run}", "trainer.max_steps=2") == 1
        err = capsys.readouterr().err
        assert err.startswith(f"error: run folder {run} is in use by pid {holder.pid}") and "run_name" in err
        assert "Traceback" not in err
        # Nothing of the first run was touched, not even Hydra's .hydra/ files.
        assert (run / ".hydra/config.yaml").read_text() == "first run\n"
        assert sorted(p.name for p in (run / "checkpoints").iterdir()) == ["step_00000002.pt"]
        with pytest.raises(RunLockError, match=f"pid {holder.pid}"):  # the trainer itself checks too
            build_trainer(compose_train("trainer.max_steps=1", "data.val=null"), run).fit()
    finally:
        holder.kill()
        holder.wait()
    # SIGKILLed: its lock and a killed write's temporary are left; the next run takes over and cleans up.
    (run / "checkpoints/step_00000004.pt.x1y2.tmp").write_bytes(b"half a checkpoint")
    (run / "checkpoints/step_00000002.pt").unlink()
    caplog.clear()
    build_trainer(compose_train("trainer.max_steps=1", "data.val=null"), run).fit()
    out = caplog.text
    assert f"taking over the stale lock {run / LOCK_FILE} of pid {holder.pid}" in out
    assert "removed 1 stale temporary file(s)" in out
    assert not list((run / "checkpoints").glob("*.tmp")) and not (run / LOCK_FILE).exists()


# ------------------------------------------------ 5. bundle.json values are typed strictly
def _edited_bundle(tmp_path: Path, block: str, key: str, value) -> Path:
    bundle = make_toy_bundle(tmp_path / "b")
    meta = json.loads((bundle / "bundle.json").read_text())
    meta[block][key] = value
    (bundle / "bundle.json").write_text(json.dumps(meta))
    return bundle


@pytest.mark.parametrize("block, key, value, message", [
    ("tracker", "subpixel", "false", r'tracker\.subpixel="false" must be true or false'),
    ("tracker", "scale_num", 2.7, r"tracker\.scale_num=2\.7 must be an integer"),
    ("tracker", "scale_num", True, r"tracker\.scale_num=true must be an integer"),
    ("tracker", "scale_num", 2, r"tracker\.scale_num must be an odd integer"),
    ("tracker", "scale_penalty", math.inf, r"tracker\.scale_penalty=inf must be a finite number"),
    ("tracker", "scale_penalty", 1.5, r"tracker\.scale_penalty=1\.5 must be a number in \(0, 1\]"),
    ("tracker", "window_influence", 2, r"tracker\.window_influence=2 must be a number in \[0, 1\]"),
    ("geometry", "context", -5, r"geometry\.context=-5 must be a number > 0"),
    ("geometry", "exemplar_size", 100, r"graphs\.template\.inputs\[0\]\.shape \[1, 3, 127, 127\] does not match "
                                       r"geometry\.exemplar_size=100"),
    ("geometry", "response_size", 16, r"graphs\.search\.outputs 'response' .* geometry\.response_size"),
])
def test_bundle_values_are_typed_and_ranged_naming_the_key(tmp_path, block, key, value, message):
    with pytest.raises(BundleError, match=message):
        load_tracker(_edited_bundle(tmp_path, block, key, value))


def test_graphs_that_bundle_json_does_not_describe_are_refused(tmp_path):
    bundle = make_toy_bundle(tmp_path / "b")
    meta = json.loads((bundle / "bundle.json").read_text())
    meta["geometry"]["response_size"] = 16  # consistent with the recorded shape below, not with search.onnx
    meta["graphs"]["search"]["outputs"][0]["shape"] = ["N", 1, 16, 16]
    (bundle / "bundle.json").write_text(json.dumps(meta))
    with pytest.raises(BundleError, match=r"search\.onnx output 'response' has shape \['N', 1, 17, 17\]"):
        load_tracker(bundle)


@pytest.mark.parametrize("key, value, message", [("top_k", 2.5, r"tracker\.top_k=2\.5 must be an integer"),
                                                 ("nms_iou", "0.5", r'tracker\.nms_iou="0\.5" must be a finite'),
                                                 ("penalty_k", -1, r"tracker\.penalty_k=-1 must be a number >= 0")])
def test_rpn_values_are_typed_naming_the_key(key, value, message):
    with pytest.raises(BundleError, match=message):
        RPNParams.from_meta(rpn_meta(**{key: value}))


# ------------------------------------------------ 6. config errors name the setting
@pytest.mark.parametrize("overrides, message", [
    (("trainer.batch_size=0", "data.val=null"), r"trainer\.batch_size=0 must be a positive integer"),
    (("trainer.log_every=-1",), r"trainer\.log_every=-1 must be an integer >= 0"),
    (("+trainer.max_step=3",), r"trainer\.max_step: not a trainer setting"),
    (("optim.lr=-1",), r"optim\.lr=-1 must be a finite number > 0"),
    (("data.search_size=100",), r"data\.search_size=100 must exceed data\.exemplar_size=127"),
    (("data.exemplar_size=50", "data.search_size=120"), r"data\.exemplar_size=50 is too small for AlexNet"),
    (("schedule.warmup_steps=-1",), r"schedule\.warmup_steps=-1 must be an integer >= 0"),
    (("trainer.ema=1.5",), r"trainer\.ema=1\.5 must be a finite number >= 0\.0 and <= 1\.0"),
    (("optim._target_=builtins.print",), r"optim\._target_='builtins\.print' is not a torch\.optim\.Optimizer"),
    (("model=siamrpn", "model.hooks.freeze_backbone.layers=[conv9]"), r"FreezeBackbone layers=\['conv9'\]: \['conv9'\] are not modules of AlexNet"),
    (("trainer.hooks=[{_target_:builtins.dict}]",), r"trainer\.hooks\[0\]\._target_='builtins\.dict' builds a dict"),
])
def test_bad_settings_fail_before_anything_is_built_naming_the_setting(tmp_path, overrides, message):
    with pytest.raises(ConfigError, match=message):
        build_trainer(compose_train(*overrides), tmp_path)
    assert not tmp_path.joinpath("checkpoints").exists()


def test_train_cli_reports_a_bad_setting_in_one_line(tmp_path, capsys, monkeypatch):
    code = train_cli(monkeypatch, "experiment=tiny", f"hydra.run.dir={tmp_path}/run", "trainer.max_steps=abc")
    assert code == 1
    assert capsys.readouterr().err.strip() == "error: trainer.max_steps='abc' must be a positive integer"
    code = train_cli(monkeypatch, "experiment=siamrpn", f"hydra.run.dir={tmp_path}/run",
                     "model.task.freeze_backbone_steps=100")
    assert code == 1
    assert capsys.readouterr().err.strip() == ("error: model.task.freeze_backbone_steps is no longer a setting; "
                                               "use model.hooks.freeze_backbone.steps instead")


# ------------------------------------------------ 7. frames
@pytest.fixture
def clip_with_a_truncated_jpeg(tmp_path):
    frames, boxes = make_square_clip(6)
    folder = tmp_path / "frames"
    folder.mkdir()
    for i, frame in enumerate(frames):
        cv2.imwrite(str(folder / f"{i}.jpg"), frame)
    bad = folder / "3.jpg"
    bad.write_bytes(bad.read_bytes()[: bad.stat().st_size // 2])  # cut short, as by a crash mid-copy
    assert cv2.imread(str(bad)) is not None  # the probe: cv2 decodes it without an error
    return folder, boxes[0], bad


def _track(bundle, folder, box, out, *extra):
    box_text = ",".join(f"{v:g}" for v in box)
    return subprocess.run([PYTHON, "-m", "siamtrack.cli.track", f"bundle={bundle}", f"input={folder}",
                           f"box=[{box_text}]", f"output={out}", "threads=1", "show_progress=false", *extra],
                          cwd=ROOT, capture_output=True, text=True, timeout=120)


def test_a_truncated_jpeg_stops_tracking_naming_it_and_keeps_what_was_tracked(clip_with_a_truncated_jpeg, tmp_path):
    folder, box, bad = clip_with_a_truncated_jpeg
    bundle = make_toy_bundle(tmp_path / "bundle")
    proc = _track(bundle, folder, box, tmp_path / "out")
    assert proc.returncode == 1 and "Traceback" not in proc.stderr
    # cv2.imdecode refuses it in some OpenCV builds; the end-of-image check catches it in the others.
    assert re.search(rf"tracking stopped at frame 3: (image {bad} is a truncated JPEG|cannot decode image {bad})",
                     proc.stderr), proc.stderr
    assert "on_bad_frame=skip" in proc.stderr
    assert np.loadtxt(tmp_path / "out/boxes.txt", delimiter=",", ndmin=2).shape == (3, 4)
    assert len(np.loadtxt(tmp_path / "out/scores.txt", ndmin=1)) == 3
    skipped = _track(bundle, folder, box, tmp_path / "skip", "on_bad_frame=skip")
    assert skipped.returncode == 0, skipped.stderr
    assert "skipped 1 unreadable frame(s)" in skipped.stdout
    assert (tmp_path / "skip/skipped_frames.txt").read_text() == "3.jpg\n"
    assert np.loadtxt(tmp_path / "skip/boxes.txt", delimiter=",", ndmin=2).shape == (5, 4)


def test_frame_reader_never_skips_the_first_frame(clip_with_a_truncated_jpeg):
    folder, _, bad = clip_with_a_truncated_jpeg
    assert not _jpeg_complete(bad.read_bytes()) and _jpeg_complete((folder / "2.jpg").read_bytes())
    reader = FrameReader(folder, on_bad_frame="skip")
    assert len(list(reader)) == 5 and reader.skipped == [bad]
    (folder / "0.jpg").write_bytes(b"not an image")
    with pytest.raises(FrameError, match=r"frame 0: cannot decode image .*0\.jpg.*initial box"):
        list(FrameReader(folder, on_bad_frame="skip"))


def test_update_refuses_a_frame_of_another_size(tmp_path):
    frame, small = np.zeros((240, 320, 3), np.uint8), np.zeros((200, 300, 3), np.uint8)
    for tracker in (load_tracker(make_toy_bundle(tmp_path / "b")), SiamRPNTracker(FakeRPN({}), rpn_meta())):
        tracker.init(frame, (100.0, 80.0, 40.0, 40.0))
        with pytest.raises(ValueError, match=r"frame is 300x200 .* initialised on a 320x240 frame"):
            tracker.update(small)
        tracker.update(frame)  # the right size still tracks
