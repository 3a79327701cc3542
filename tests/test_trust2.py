"""Issue 38's probes: bounded work from untrusted files, hashes over every byte, crash-safe publish, unmixed runs.

Each test reproduces one probe: a small file whose content claims a large
network or a huge tracker setting, ONNX external data beside a hashed graph,
a SIGKILL at every step of publishing a bundle, two runs on one folder, a
symbolic link planted as ``run.lock``, a refused config holding a nested
``_target_``, buffers poisoned by a finite loss, a truncated TraX message,
and the inputs that used to end in a traceback.
"""

from __future__ import annotations

import copy
import hashlib
import json
import os
import re
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import onnx
import pytest
import torch
from omegaconf import OmegaConf

from conftest import PYTHON, ROOT, compose_train
from siamtrack.runtime import BundleError, load_bundle_meta, load_tracker
from test_runtime_bundle import make_toy_bundle


def folder_bytes(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir()) if p.is_file()}


def rehash(bundle: Path, graph: str) -> None:
    """Record ``<graph>.onnx``'s current sha256 in the bundle's ``bundle.json``."""
    meta = json.loads((bundle / "bundle.json").read_text())
    meta["files"][graph]["sha256"] = hashlib.sha256((bundle / f"{graph}.onnx").read_bytes()).hexdigest()
    (bundle / "bundle.json").write_text(json.dumps(meta, indent=2))


def variant(folder: Path, tag: str) -> Path:
    """The toy bundle with both graphs and bundle.json made different (a graph doc string, a tracker value)."""
    make_toy_bundle(folder, tracker={"window_influence": 0.3 if tag == "new" else 0.176})
    for graph in ("template", "search"):
        model = onnx.load(str(folder / f"{graph}.onnx"))
        model.doc_string = f"{tag} {graph}"
        onnx.save(model, str(folder / f"{graph}.onnx"))
        rehash(folder, graph)
    return folder


# ------------------------------------------------ crash-safe publish
# Publishes the bundle in argv[2] into argv[1] through staged_bundle, SIGKILLed before its argv[3]-th
# file-system change of the publish (0: never); argv[4] == "fallback": as if renameat2 were missing.
PUBLISH = textwrap.dedent("""
    import os, shutil, signal, sys
    from pathlib import Path
    import siamtrack.export.staging as staging

    out, new, kill_at, mode = Path(sys.argv[1]), Path(sys.argv[2]), int(sys.argv[3]), sys.argv[4]
    calls, armed = 0, False

    def counted(fn):
        def wrapper(*args, **kwargs):
            global calls
            if armed:
                calls += 1
                if calls == kill_at:
                    os.kill(os.getpid(), signal.SIGKILL)
            return fn(*args, **kwargs)
        return wrapper

    for module, name in ((os, "rename"), (os, "replace"), (os, "link"), (os, "symlink"), (os, "unlink"),
                         (os, "rmdir"), (os, "chmod"), (shutil, "rmtree"), (shutil, "copy2"),
                         (staging, "_exchange")):
        setattr(module, name, counted(getattr(module, name)))
    if mode == "fallback":
        staging._exchange = counted(lambda a, b: False)
    with staging.staged_bundle(out) as stage:
        for path in new.iterdir():
            shutil.copyfile(path, stage / path.name)
        armed = True
    print("published", calls)
""")


def publish(out: Path, new: Path, kill_at: int, mode: str, driver: Path) -> subprocess.CompletedProcess:
    return subprocess.run([PYTHON, str(driver), str(out), str(new), str(kill_at), mode], cwd=ROOT,
                          env={**os.environ, "PYTHONPATH": str(ROOT)}, capture_output=True, text=True, timeout=60)


@pytest.mark.parametrize("mode", ["exchange", "fallback"])
def test_a_sigkill_at_any_step_of_the_publish_leaves_the_old_or_the_new_bundle(tmp_path, mode):
    driver = tmp_path / "publish.py"
    driver.write_text(PUBLISH)
    new = variant(tmp_path / "new", "new")
    old_files = folder_bytes(variant(tmp_path / "old", "old"))
    new_files = folder_bytes(new)
    assert old_files["bundle.json"] != new_files["bundle.json"] and old_files["template.onnx"] != new_files[
        "template.onnx"]
    seen = set()
    for kill_at in range(1, 40):
        out = tmp_path / f"k{kill_at}" / "bundle"
        out.mkdir(parents=True)
        for name, data in old_files.items():
            (out / name).write_bytes(data)
        (out / "notes.txt").write_text("the user's own file\n")  # not a bundle file: it stays
        proc = publish(out, new, kill_at, mode, driver)
        if proc.returncode == 0:
            assert "published" in proc.stdout
            break
        assert proc.returncode == -signal.SIGKILL, proc.stderr
        if not out.exists():  # the fallback's window: the previous bundle waits beside it, named by the runtime
            assert mode == "fallback"
            with pytest.raises(BundleError, match=r"interrupted export left the previous bundle in .*\.previous-"):
                load_bundle_meta(out)
            from siamtrack.export.staging import staged_bundle

            with pytest.raises(RuntimeError, match="no new bundle"):
                with staged_bundle(out):  # the next export moves it back before anything else
                    raise RuntimeError("no new bundle")
        load_bundle_meta(out)  # complete and hash-verified, whichever it is
        files = folder_bytes(out)
        assert files.pop("notes.txt") == b"the user's own file\n"
        assert files in (old_files, new_files), kill_at
        seen.add("old" if files == old_files else "new")
    else:
        raise AssertionError("the publish never completed")
    assert seen == {"old", "new"}  # kills landed on both sides of the switch
    assert folder_bytes(out) == {**new_files, "notes.txt": b"the user's own file\n"}
    assert sorted(p.name for p in out.parent.iterdir()) == ["bundle"]


def test_the_next_export_removes_what_killed_exports_left_with_a_note(tmp_path, caplog):
    from siamtrack.export.staging import staged_bundle

    driver = tmp_path / "publish.py"
    driver.write_text(PUBLISH)
    new = variant(tmp_path / "new", "new")
    out = variant(tmp_path / "x" / "bundle", "old")
    assert publish(out, new, 1, "exchange", driver).returncode == -signal.SIGKILL  # killed with its stage full
    stale = [p.name for p in out.parent.iterdir() if p.is_dir() and p.name != "bundle"]
    assert len(stale) == 1 and stale[0].startswith(".bundle.export-")
    assert (out.parent / f"{stale[0]}.lock").is_file()
    with staged_bundle(out) as stage:
        assert f"removed 1 staging folder(s) left in {out.parent} by interrupted exports of bundle ({stale[0]})" \
            in caplog.text
        with pytest.raises(RuntimeError, match="a second export fails"):
            with staged_bundle(out):  # its clean-up leaves the first export's live stage alone
                raise RuntimeError("a second export fails")
        assert stage.is_dir()
        for path in new.iterdir():
            (stage / path.name).write_bytes(path.read_bytes())
    assert sorted(p.name for p in out.parent.iterdir()) == ["bundle"]
    assert folder_bytes(out) == folder_bytes(new)


# ------------------------------------------------ bounded work from untrusted input
#: Prepended to the probes that must not allocate: the address space is capped (as the reviewers' ``ulimit -v
#: 4000000``), so a regression fails with a MemoryError instead of taking the test machine's memory.
CAP = "import resource; resource.setrlimit(resource.RLIMIT_AS, (4_000_000 * 1024, 4_000_000 * 1024))\n"


def run_capped(code: str, *args: str, timeout: int = 300) -> subprocess.CompletedProcess:
    return subprocess.run([PYTHON, "-c", CAP + code, *args], cwd=ROOT, capture_output=True, text=True,
                          timeout=timeout, env={**os.environ, "PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": "1",
                                                "HYDRA_FULL_ERROR": "0"})


@pytest.fixture(scope="module")
def run_config() -> dict:
    return OmegaConf.to_container(compose_train("data.val=null"), resolve=True)


@pytest.fixture(scope="module")
def narrow_checkpoint(tmp_path_factory, run_config) -> Path:
    """A real checkpoint of a 1/16-wide SiamFC whose stored config says ``width: 64`` (the reviewers' probe)."""
    from siamtrack.engine.checkpoint import save_checkpoint
    from siamtrack.export.model_io import network_from_config

    config = copy.deepcopy(run_config)
    config["model"]["net"]["backbone"]["width"] = 0.0625
    net = network_from_config(config, "test")
    config["model"]["net"]["backbone"]["width"] = 64
    path = tmp_path_factory.mktemp("narrow") / "step_00000000.pt"
    return save_checkpoint(path, {"step": 0, "modules": {"model": net.state_dict()}, "config": config})


def test_a_checkpoint_whose_config_claims_a_wider_network_fails_before_the_network_exists(narrow_checkpoint, tmp_path):
    assert narrow_checkpoint.stat().st_size < 100_000  # the file is small; width 64 would be 5 GB of weights
    out = tmp_path / "bundle"
    proc = run_capped("from siamtrack.cli.export import main; main()", f"checkpoint={narrow_checkpoint}",
                      f"output={out}", "hydra/job_logging=none", "hydra/hydra_logging=none")
    assert proc.returncode == 1 and "Traceback" not in proc.stderr and "MemoryError" not in proc.stderr, proc.stderr
    first = proc.stderr.strip().splitlines()[0]
    assert first.startswith(f"error: checkpoint {narrow_checkpoint}: its weights do not fit the network its config")
    assert "backbone.conv1.0.weight is [6, 3, 11, 11] in the file, [6144, 3, 11, 11] in the network" in first
    assert not out.exists()


def test_the_network_is_measured_on_the_meta_device_before_it_is_built(narrow_checkpoint):
    # The mechanism, family-agnostic: with the sizes refused, no constructor ran outside the meta device.
    code = textwrap.dedent("""
        import sys
        import siamtrack.models.backbones.alexnet as alexnet
        from siamtrack.engine.checkpoint import CheckpointError
        from siamtrack.export.model_io import load_model

        devices, real_init = [], alexnet.AlexNet.__init__

        def spy(self, *args, **kwargs):
            real_init(self, *args, **kwargs)
            devices.append(next(self.parameters()).device.type)

        alexnet.AlexNet.__init__ = spy
        try:
            load_model(sys.argv[1])
        except CheckpointError as err:
            print("refused:", err)
        print("devices:", devices)
    """)
    proc = run_capped(code, str(narrow_checkpoint))
    assert proc.returncode == 0, proc.stderr
    assert "refused: checkpoint" in proc.stdout and "do not fit" in proc.stdout
    assert "devices: ['meta']" in proc.stdout


def test_tensors_larger_than_their_stored_data_are_refused_before_they_are_read(run_config, tmp_path):
    from siamtrack.stored_tensors import expanded_tensors

    huge = torch.zeros(1).expand(10 ** 6, 10 ** 6)  # 8 bytes of data read as a 4 TB tensor
    path = tmp_path / "step_00000001.pt"
    torch.save({"modules": {"model": {"w": huge}}, "config": run_config}, path)
    assert path.stat().st_size < 10_000 and torch.load(path, weights_only=True)["modules"]["model"]["w"].shape == (
        10 ** 6, 10 ** 6)
    assert expanded_tensors(torch.load(path, weights_only=True)) == ["modules.model.w"]
    # Capped: the finiteness check this must come before would allocate 10^12 booleans.
    proc = run_capped("import sys\nfrom siamtrack.engine.checkpoint import load_checkpoint\nload_checkpoint(sys.argv[1])",
                      str(path))
    assert proc.returncode == 1 and "MemoryError" not in proc.stderr
    assert re.search(r"CheckpointError: checkpoint .*step_00000001\.pt holds 1 tensor\(s\) that claim more values "
                     r"than the file stores \(stride-0 or overlapping views, e\.g\. modules\.model\.w\)", proc.stderr)


def test_importers_measure_the_described_network_against_the_file(tmp_path):
    pth = tmp_path / "siamfc.pth"
    torch.save({f"backbone.conv{i}.0.weight": torch.zeros(1, 1, 1, 1).expand(200_000, 3, 11, 11)
                for i in range(1, 6)}, pth)  # a 3 KB file whose widths say 80 GB
    yaml_path = tmp_path / "config.yaml"
    yaml_path.write_text("META_ARC: siamrpn_alex_dwxcorr\nBACKBONE:\n  TYPE: alexnetlegacy\n  KWARGS:\n"
                         "    width_mult: 60\nADJUST:\n  ADJUST: false\nRPN:\n  TYPE: DepthwiseRPN\n  KWARGS:\n"
                         "    anchor_num: 5\n    in_channels: 15360\n    out_channels: 256\n"
                         "TRACK:\n  INSTANCE_SIZE: 287\n  BASE_SIZE: 0\n")  # 8.8 GB before the checkpoint is read
    small = tmp_path / "model.pth"
    torch.save({"backbone.features.0.weight": torch.zeros(96, 3, 11, 11)}, small)
    code = textwrap.dedent("""
        import sys
        from siamtrack.export.importers import WeightImportError, load_source
        try:
            load_source(*sys.argv[1:3], config=sys.argv[3] if len(sys.argv) > 3 else None)
        except WeightImportError as err:
            print(err)
    """)
    proc = run_capped(code, "siamfc-pytorch", str(pth))
    assert proc.returncode == 0, proc.stderr
    assert "key 'backbone.conv1.0.weight' claims shape [200000, 3, 11, 11] but the file stores 4 bytes" in proc.stdout
    proc = run_capped(code, "pysot", str(small), str(yaml_path))
    assert proc.returncode == 0, proc.stderr  # checked key by key on the meta device, nothing allocated
    assert "does not match pysot's ModelBuilder (alexnetlegacy width_mult 60 + DepthwiseRPN)" in proc.stdout
    assert "'backbone.features.0.weight' has shape [96, 3, 11, 11], expected [5760, 3, 11, 11]" in proc.stdout


def test_a_siamrpnpp_config_claiming_a_wide_backbone_is_measured_before_it_is_built(tmp_path):
    from siamtrack.models.backbones.pysot_nets import PysotMobileNetV2
    from test_import_pysot_rpnpp import CASES, YAML

    with torch.device("meta"):  # the channels a consistent config must name for width_mult 60
        wide = PysotMobileNetV2(width=60, last_layer=7, bn_eval=True, imagenet_input=False)
    channels = [wide.info(f"layer{i}").channels for i in (3, 5, 7)]
    config = tmp_path / "config.yaml"
    config.write_text(YAML.format(**{**CASES["mobilev2"], "adjust_in": channels,
                                     "kwargs": "        used_layers: [3, 5, 7]\n        width_mult: 60"}))
    small = tmp_path / "model.pth"
    torch.save({"backbone.layer0.0.weight": torch.zeros(44, 3, 3, 3)}, small)
    code = textwrap.dedent("""
        import sys
        from siamtrack.export.importers import WeightImportError, load_source
        try:
            load_source("pysot", sys.argv[1], config=sys.argv[2])
        except WeightImportError as err:
            print(err)
    """)
    proc = run_capped(code, str(small), str(config))
    assert proc.returncode == 0, proc.stderr  # no MemoryError under the cap: nothing of that width was allocated
    assert "does not match pysot's ModelBuilder (mobilenetv2 + AdjustAllLayer + MultiRPN)" in proc.stdout
    assert "'backbone.layer0.0.weight' has shape [44, 3, 3, 3], expected [1920, 3, 3, 3]" in proc.stdout


def test_tensors_sharing_one_storage_cannot_size_a_network_beyond_the_file(tmp_path):
    from siamtrack.export.importers import WeightImportError, load_source
    from test_import_weights import _small_siamfc_pytorch

    _, state = _small_siamfc_pytorch()
    load_source("siamfc-pytorch", _save_state(tmp_path / "good.pth", state))
    # Every float tensor a view of one storage: names and shapes are right, the values are not all there.
    base = torch.zeros(max(v.numel() for v in state.values()))
    shared = {k: base[:v.numel()].view(v.shape) if v.is_floating_point() else v for k, v in state.items()}
    path = _save_state(tmp_path / "shared.pth", shared)
    assert path.stat().st_size < (tmp_path / "good.pth").stat().st_size / 2
    with pytest.raises(WeightImportError, match=r"shared\.pth: the network it describes holds [\d,]+ values, but the "
                                                r"file stores only [\d,]+; refusing to build it"):
        load_source("siamfc-pytorch", path)


def _save_state(path: Path, state: dict) -> Path:
    torch.save(state, path)
    return path


@pytest.mark.parametrize("block, key, value, message", [
    ("tracker", "response_up", 100000, r"tracker\.response_up=100000 must be an integer in \[1, 64\]"),
    ("tracker", "scale_num", 20001, r"tracker\.scale_num=20001 must be an integer in \[1, 15\]"),
    ("geometry", "total_stride", 10 ** 9, r"geometry\.total_stride=1000000000 must be an integer in \[1, 1024\]"),
])
def test_bundle_values_that_would_cost_gigabytes_are_refused_naming_the_key(tmp_path, block, key, value, message):
    bundle = make_toy_bundle(tmp_path / "b")
    meta = json.loads((bundle / "bundle.json").read_text())
    meta[block][key] = value
    (bundle / "bundle.json").write_text(json.dumps(meta))
    # Capped: a tracker built with such a value asks for terabytes (response_up) or gigabytes (scale_num).
    proc = run_capped("import sys\nfrom siamtrack.runtime import load_tracker\nload_tracker(sys.argv[1])", str(bundle))
    assert proc.returncode == 1 and "MemoryError" not in proc.stderr
    assert re.search(r"BundleError: .*bundle\.json: " + message, proc.stderr), proc.stderr


def test_the_upsampled_map_is_bounded_with_the_response_size():
    from siamtrack.runtime.siamfc import ScoreMapParams
    from test_runtime_bundle import TOY_META

    meta = copy.deepcopy(TOY_META)
    meta["tracker"]["response_up"] = 64  # allowed alone, but 17 x 64 = 1088 is fine ...
    assert ScoreMapParams.from_meta(meta).response_up == 64
    meta["geometry"]["response_size"] = 33
    meta["graphs"]["search"]["outputs"][0]["shape"] = ["N", 1, 33, 33]  # ... and 33 x 64 = 2112 is not
    with pytest.raises(BundleError, match=r"tracker\.response_up=64 with geometry\.response_size=33 gives a "
                                          r"2112x2112 upsampled map; at most 2048"):
        ScoreMapParams.from_meta(meta)


def test_absurd_boxes_and_ground_truth_are_refused_naming_them(tmp_path):
    from siamtrack.data.readers import AnnotationError, parse_boxes
    from siamtrack.geometry import validate_box

    with pytest.raises(ValueError, match=r"box \[0\.0, 0\.0, 1e\+30, 1e\+30\] has a value beyond ±1e\+06 pixels"):
        validate_box([0, 0, 1e30, 1e30], "box")
    gt = tmp_path / "groundtruth.txt"
    gt.write_text("10,10,20,20\n10,10,1e300,20\n")
    with pytest.raises(AnnotationError, match=rf"{re.escape(str(gt))}: line 2: value 1e\+300 lies beyond ±1e\+06"):
        parse_boxes(gt)
    clip = tmp_path / "clip"
    clip.mkdir()
    import cv2

    cv2.imwrite(str(clip / "0.png"), np.zeros((48, 64, 3), np.uint8))
    proc = subprocess.run([PYTHON, "-m", "siamtrack.cli.track", f"bundle={make_toy_bundle(tmp_path / 'b')}",
                           f"input={clip}", "box=[0,0,1e30,1e30]", f"output={tmp_path / 'out'}", "show_progress=false"],
                          cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 1 and "Traceback" not in proc.stderr
    assert proc.stderr.strip().splitlines() == ["error: box [0.0, 0.0, 1e+30, 1e+30] has a value beyond ±1e+06 "
                                                "pixels; give it in pixels of the frame"]


# ------------------------------------------------ integrity over every byte a bundle loads
def bundle_with_external_data(folder: Path) -> Path:
    """The shipped bundle with template.onnx's weights moved to ``w.bin`` beside it (hash of the .onnx recorded)."""
    import shutil

    bundle = Path(shutil.copytree(ROOT / "exported/siamfc_mobilenetv2", folder))
    model = onnx.load(str(bundle / "template.onnx"))
    onnx.save_model(model, str(bundle / "template.onnx"), save_as_external_data=True, all_tensors_to_one_file=True,
                    location="w.bin", size_threshold=0)
    rehash(bundle, "template")
    return bundle


def test_graphs_with_external_data_are_refused_so_no_unhashed_byte_is_loaded(tmp_path):
    import onnxruntime as ort

    bundle = bundle_with_external_data(tmp_path / "b")
    # The probe is real: onnxruntime reads w.bin, and zeroing part of it changes the output with no error.
    exemplar = np.random.default_rng(0).uniform(0, 255, (1, 3, 127, 127)).astype(np.float32)

    def template_output() -> np.ndarray:
        session = ort.InferenceSession(str(bundle / "template.onnx"), providers=["CPUExecutionProvider"])
        return session.run(None, {"exemplar": exemplar})[0]

    before = template_output()
    data = bytearray((bundle / "w.bin").read_bytes())
    data[:4096] = bytes(min(4096, len(data)))
    (bundle / "w.bin").write_bytes(bytes(data))
    assert not np.allclose(template_output(), before)
    message = (r"bundle file 'template\.onnx' \(files\.template\) in .* keeps \d+ tensor\(s\) in external data "
               r"files \(e\.g\. '.*' in 'w\.bin'\), which the hashes in bundle\.json do not cover")
    with pytest.raises(BundleError, match=message):
        load_tracker(bundle)
    # siamtrack-export bundle= (retune) refuses it too, and writes nothing.
    from siamtrack.export.retune import retune_bundle

    with pytest.raises(BundleError, match=message):
        retune_bundle(bundle, tmp_path / "retuned", {"window_influence": 0.3})
    assert not (tmp_path / "retuned").exists()


def test_an_onnx_file_onnxruntime_cannot_load_ends_in_one_line_naming_it(tmp_path):
    bundle = make_toy_bundle(tmp_path / "b")
    model = onnx.load(str(bundle / "search.onnx"))
    model.graph.node[0].domain = "com.example.custom"  # an operator no onnxruntime build has
    model.opset_import.append(onnx.helper.make_opsetid("com.example.custom", 1))
    onnx.save(model, str(bundle / "search.onnx"))
    rehash(bundle, "search")
    with pytest.raises(BundleError, match=rf"onnxruntime cannot load {re.escape(str(bundle / 'search.onnx'))} "
                                          r"\(files\.search of .*bundle\.json\): \w+: .*com\.example\.custom"):
        load_tracker(bundle)
    clip = tmp_path / "clip"
    clip.mkdir()
    import cv2

    cv2.imwrite(str(clip / "0.png"), np.zeros((48, 64, 3), np.uint8))
    proc = subprocess.run([PYTHON, "-m", "siamtrack.cli.track", f"bundle={bundle}", f"input={clip}",
                           "box=[5,5,20,20]", f"output={tmp_path / 'out'}", "show_progress=false"],
                          cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 1 and "Traceback" not in proc.stderr, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"error: onnxruntime cannot load {bundle / 'search.onnx'}")


def test_a_deeply_nested_bundle_json_ends_in_one_line_in_every_app(tmp_path):
    bundle = tmp_path / "deep"
    bundle.mkdir()
    (bundle / "bundle.json").write_text("[" * 100_000 + "]" * 100_000)
    with pytest.raises(BundleError, match="nested too deeply to be a bundle.json"):
        load_bundle_meta(bundle)
    shallow = tmp_path / "shallow"  # JSON parses it, copying the blocks recursed without end
    make_toy_bundle(shallow)
    meta = json.loads((shallow / "bundle.json").read_text())
    meta["extra"] = json.loads("[" * 900 + "]" * 900)
    (shallow / "bundle.json").write_text(json.dumps(meta))
    with pytest.raises(BundleError, match="nested too deeply"):
        load_bundle_meta(shallow)
    import cv2

    clip = tmp_path / "clip"
    clip.mkdir()
    cv2.imwrite(str(clip / "0.png"), np.zeros((48, 64, 3), np.uint8))
    for app, args in (("track", [f"input={clip}", "box=[1,1,5,5]", f"output={tmp_path / 'out'}"]), ("trax", []),
                      ("eval", ["baselines=[]", f"output={tmp_path / 'eval'}"]), ("bench runtime", [])):
        command = [PYTHON, "-m", f"siamtrack.cli.{app.split()[0]}", *app.split()[1:], f"bundle={bundle}", *args]
        proc = subprocess.run(command, cwd=ROOT, capture_output=True, text=True, timeout=120,
                              stdin=subprocess.DEVNULL)
        assert proc.returncode == 1, (app, proc.stderr)
        assert "Traceback" not in proc.stderr and "RecursionError" not in proc.stderr, (app, proc.stderr)
        assert "nested too deeply to be a bundle.json" in proc.stderr.strip().splitlines()[-1], (app, proc.stderr)


# ------------------------------------------------ run folders that cannot mix
def train_cli(monkeypatch, *args: str) -> int | str | None:
    """``siamtrack-train args...`` in this process (the console entry point, Hydra and all); its exit code
    (``None``: it returned)."""
    from siamtrack.cli.train import main

    monkeypatch.setattr(sys, "argv", ["siamtrack-train", *args, "hydra/job_logging=none", "hydra/hydra_logging=none"])
    try:
        main()
    except SystemExit as stopped:
        return stopped.code
    return None


# Runs the RunFolderCheck callback of configs/train.yaml on argv[1] (what Hydra calls before it writes .hydra/)
# and then holds on, as a run that has started would.
STARTED = textwrap.dedent("""
    import sys, time
    from omegaconf import OmegaConf
    from siamtrack.cli.train import RunFolderCheck

    RunFolderCheck().on_run_start(OmegaConf.create({"hydra": {"run": {"dir": sys.argv[1]}}, "trainer": {}}))
    print("started", flush=True)
    time.sleep(300)
""")


def test_the_run_lock_is_taken_before_hydra_writes_into_the_run_folder(tmp_path, monkeypatch, capsys):
    run = tmp_path / "run"
    first = subprocess.Popen([PYTHON, "-c", STARTED, str(run)], cwd=ROOT, stdout=subprocess.PIPE, text=True,
                             env={**os.environ, "PYTHONPATH": str(ROOT)})
    try:
        assert first.stdout.readline().strip() == "started"
        # The other of two simultaneous starts: its own check comes after the first one's, Hydra's .hydra/ after both.
        assert train_cli(monkeypatch, "experiment=tiny", f"hydra.run.dir={run}", "trainer.max_steps=1",
                         "seed=22") == 1
        assert capsys.readouterr().err.startswith(f"error: run folder {run} is in use by pid {first.pid}")
        assert sorted(p.name for p in run.iterdir()) == ["run.lock"]  # no .hydra/ of the refused run
    finally:
        first.kill()
        first.wait()


def test_simultaneous_starts_leave_one_run_with_its_own_hydra_files(tmp_path):
    run = tmp_path / "run"
    env = {**os.environ, "PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": "1"}
    starts = [subprocess.Popen([PYTHON, "-m", "siamtrack.cli.train", "experiment=tiny", f"hydra.run.dir={run}",
                                "trainer.max_steps=1", "data.val=null", f"seed={seed}"], cwd=ROOT, env=env,
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for seed in (11, 22, 33)]
    done = [(p.wait(timeout=300), p.communicate()[1]) for p in starts]
    winners = [i for i, (code, _) in enumerate(done) if code == 0]
    assert len(winners) == 1, done
    for code, err in (d for i, d in enumerate(done) if i not in winners):
        assert code == 1 and re.match(rf"error: run folder {re.escape(str(run))} (is in use by pid \d+|already holds)",
                                      err), err
    seed = (11, 22, 33)[winners[0]]
    assert f"seed={seed}" in (run / ".hydra/overrides.yaml").read_text()
    assert OmegaConf.load(run / ".hydra/config.yaml").seed == seed
    assert torch.load(run / "checkpoints/step_00000001.pt", weights_only=True)["config"]["seed"] == seed


def test_a_new_run_into_a_folder_with_another_runs_checkpoints_is_refused(tmp_path, monkeypatch, capsys):
    from siamtrack.engine.build import build_trainer
    from siamtrack.engine.checkpoint import CheckpointError

    run = tmp_path / "run"
    assert train_cli(monkeypatch, "experiment=tiny", f"hydra.run.dir={run}", "trainer.max_steps=2", "seed=11",
                     "data.val=null") is None
    hydra_files = {p.name: p.read_bytes() for p in (run / ".hydra").iterdir()}
    weights = (run / "checkpoints/step_00000002.pt").read_bytes()
    capsys.readouterr()
    assert train_cli(monkeypatch, "experiment=tiny", f"hydra.run.dir={run}", "trainer.max_steps=1", "seed=22",
                     "data.val=null") == 1
    err = capsys.readouterr().err
    assert err.startswith(f"error: run folder {run} already holds the checkpoints of a run (1 file(s), newest "
                          "step_00000002.pt); continue that run with trainer.resume=auto")
    assert {p.name: p.read_bytes() for p in (run / ".hydra").iterdir()} == hydra_files
    assert sorted(p.name for p in (run / "checkpoints").iterdir()) == ["step_00000002.pt"]
    assert (run / "checkpoints/step_00000002.pt").read_bytes() == weights and not (run / "run.lock").exists()
    with pytest.raises(CheckpointError, match="already holds the checkpoints of a run"):  # the trainer checks too
        build_trainer(compose_train("trainer.max_steps=1", "data.val=null", "seed=22"), run).fit()
    resumed = build_trainer(compose_train("trainer.max_steps=3", "data.val=null", "seed=11", "trainer.resume=auto"),
                            run).fit()
    assert resumed["step"] == 3  # continuing the run is what the folder is for


def test_a_symlinked_run_lock_is_refused_and_its_target_untouched(tmp_path):
    from siamtrack.engine.run_lock import LOCK_FILE, RunLockError, acquire_run_lock

    run = tmp_path / "run"
    run.mkdir()
    victim = tmp_path / "victim.txt"
    victim.write_text("precious\n")
    (run / LOCK_FILE).symlink_to(victim)
    with pytest.raises(RunLockError, match=rf"lock file {re.escape(str(run / LOCK_FILE))} is a symbolic link"):
        acquire_run_lock(run)
    assert victim.read_text() == "precious\n" and (run / LOCK_FILE).is_symlink()
    (run / LOCK_FILE).unlink()
    (run / LOCK_FILE).mkdir()  # not a regular file either
    with pytest.raises(RunLockError, match=r"is not openable|is not a regular file"):
        acquire_run_lock(run)


# ------------------------------------------------ config promises kept
@pytest.mark.parametrize("overrides, message", [
    (("+model.tracker.window_influnce=0.3",), r"model\.tracker\.window_influnce: not a tracker setting the runtime "
                                             r"reads for a 'score_map' head .*\(did you mean model\.tracker\."
                                             r"window_influence\?\)"),
    (("+model.input.meen=[0,0,0]",), r"model\.input\.meen: not an input setting of a bundle \(did you mean "
                                     r"model\.input\.mean\?\)"),
    (("model=siamrpn", "+model.tracker.scale_num=3"), r"model\.tracker\.scale_num: not a tracker setting the "
                                                      r"runtime reads for a 'rpn' head"),
])
def test_typos_in_the_bundles_blocks_are_refused_at_compose_time(tmp_path, overrides, message):
    from siamtrack.engine.build import check_train_config
    from siamtrack.engine.trainer import ConfigError

    with pytest.raises(ConfigError, match=message):
        check_train_config(compose_train(*overrides))


def test_the_optional_tracker_keys_the_runtime_reads_are_accepted():
    from siamtrack.engine.build import check_train_config

    check_train_config(compose_train("+model.tracker.subpixel=true"))
    check_train_config(compose_train("model=siamrpn", "model.tracker.top_k=3"))


@pytest.mark.parametrize("params", ["ScoreMapParams", "RPNParams"])
def test_tracker_keys_are_exactly_what_the_parser_reads(params):
    # TRACKER_KEYS is what the compose-time check allows: it must neither miss a key nor list one never read.
    from collections.abc import Mapping as AbcMapping

    import siamtrack.runtime.siamfc as siamfc
    import siamtrack.runtime.siamrpn as siamrpn
    from test_runtime_bundle import TOY_META
    from test_siamrpn import rpn_meta

    read: set[str] = set()

    class Recording(dict):
        def __contains__(self, key):
            read.add(key)
            return super().__contains__(key)

        def __getitem__(self, key):
            read.add(key)
            return super().__getitem__(key)

    cls = getattr(siamfc, params, None) or getattr(siamrpn, params)
    meta = copy.deepcopy(TOY_META if params == "ScoreMapParams" else rpn_meta())
    meta["tracker"] = Recording(meta["tracker"])
    assert isinstance(meta["tracker"], AbcMapping)
    cls.from_meta(meta)
    assert read == set(cls.TRACKER_KEYS)


def test_a_refused_config_calls_no_target(tmp_path, monkeypatch, capsys):
    canary = tmp_path / "canary"
    nested = f"+optim.foo={{_target_:pathlib.Path.touch,self:{canary}}}"
    from siamtrack.engine.build import build_trainer
    from siamtrack.engine.trainer import ConfigError

    with pytest.raises(ConfigError, match=r"optim\.foo\._target_: the values of optim are plain arguments"):
        build_trainer(compose_train(nested), tmp_path / "run")
    args = f"+optim.foo={{_target_:pathlib.Path.touch,_args_:[{canary}]}}"
    assert train_cli(monkeypatch, "experiment=tiny", f"hydra.run.dir={tmp_path}/run", args) == 1
    assert "optim.foo._target_" in capsys.readouterr().err
    schedule = f"+schedule.foo={{_target_:pathlib.Path.touch,_args_:[{canary}]}}"
    assert train_cli(monkeypatch, "experiment=tiny", f"hydra.run.dir={tmp_path}/run", schedule) == 1
    assert "schedule.foo._target_" in capsys.readouterr().err
    assert not canary.exists() and not (tmp_path / "run").exists()


@pytest.mark.parametrize("tolerance", [float("nan"), float("inf"), -1e-4])
def test_a_parity_tolerance_that_checks_nothing_is_refused(tolerance, narrow_checkpoint, tmp_path):
    from siamtrack.export.parity import ParityError, check_tolerance
    from siamtrack.export.onnx_export import export_bundle
    from siamtrack.export.bundle_from_checkpoint import spec_from_config

    with pytest.raises(ParityError, match=rf"tolerance={tolerance!r} must be a finite number >= 0"):
        check_tolerance(tolerance)
    spec = spec_from_config(torch.load(narrow_checkpoint, weights_only=True)["config"], tolerance=tolerance)
    with pytest.raises(ParityError, match="must be a finite number >= 0"):
        export_bundle(torch.nn.Identity(), spec, tmp_path / "bundle")  # refused before anything is traced
    assert not (tmp_path / "bundle").exists() and list(tmp_path.iterdir()) == []


# ------------------------------------------------ non-finite policy that sees what poisons the model
class HugePixelAtStep(torch.utils.data.Dataset):
    """One exemplar pixel of step ``step`` is 3e38: finite, but its square is not in float32."""

    def __init__(self, base, step: int, batch_size: int):
        self.base, self.step, self.batch_size, self.calls = base, step, batch_size, 0

    def __len__(self):
        return len(self.base)

    def __getitem__(self, i):
        item = self.base[i]
        if self.calls // self.batch_size == self.step and self.calls % self.batch_size == 0:
            item["exemplar"] = item["exemplar"].clone()
            item["exemplar"][0, 5, 5] = 3e38
        self.calls += 1
        return item


def test_a_finite_loss_that_poisons_batchnorm_is_skipped_or_stops_naming_the_buffer(tmp_path):
    from siamtrack.engine.build import build_trainer
    from siamtrack.engine.tasks import NonFiniteLossError
    from test_trust import NoOpAt, tensors

    settings = ("trainer.max_steps=3", "trainer.ckpt_every=1", "data.val=null")
    stop = build_trainer(compose_train(*settings), tmp_path / "stop")
    stop.train_set = HugePixelAtStep(stop.train_set, step=1, batch_size=2)
    with pytest.raises(NonFiniteLossError, match=r"buffer model\.backbone\.conv1\.1\.running_var holds NaN/inf after "
                                                 r"the forward pass of step 1 \(the loss was finite\)"):
        stop.fit()
    assert [p.name for p in (tmp_path / "stop/checkpoints").iterdir()] == ["step_00000001.pt"]

    skip = build_trainer(compose_train(*settings, "trainer.nonfinite=skip"), tmp_path / "skip")
    skip.train_set = HugePixelAtStep(skip.train_set, step=1, batch_size=2)
    ref = build_trainer(compose_train(*settings, "trainer.nonfinite=skip"), tmp_path / "ref")
    ref.train_set = HugePixelAtStep(ref.train_set, step=1, batch_size=2)
    ref.task = NoOpAt(ref.task, step=1)
    assert skip.fit()["skipped_steps"] == 1 and ref.fit()["skipped_steps"] == 0
    final = torch.load(tmp_path / "skip/checkpoints/step_00000003.pt", weights_only=True)
    expected = torch.load(tmp_path / "ref/checkpoints/step_00000003.pt", weights_only=True)
    for part in ("modules", "optimizers"):
        mine, theirs = dict(tensors(final[part])), dict(tensors(expected[part]))
        assert mine.keys() == theirs.keys() and all(torch.equal(mine[k], theirs[k]) for k in mine), part


def test_bad_pixels_are_caught_where_pairs_are_made_naming_the_source():
    from siamtrack.data.pairs import TrackingPairs
    from siamtrack.data.sequence import Sequence

    frames = [np.full((120, 160, 3), 100.0, np.float32) for _ in range(4)]
    frames[2][60, 80, 1] = np.nan  # a reader of one's own that yields float frames
    boxes = np.array([[60.0, 40.0, 30.0, 30.0]] * 4)
    pairs = TrackingPairs(sequences=[Sequence(name="clip", boxes=boxes, frames=frames)], name="my-reader:clips",
                          length=40, verbose=False)
    bad = []
    for i in range(len(pairs)):
        try:
            pairs[i]
        except ValueError as err:
            bad.append((i, str(err)))
    assert bad, "no pair used frame 2"
    i, message = bad[0]
    assert message.startswith(f"my-reader:clips pair {i}: the ") and "crop holds" in message
    assert "pixel value(s) that are not raw 0..255 values (first: nan)" in message
    frames[2][60, 80, 1] = 3e38
    with pytest.raises(ValueError, match=r"not raw 0\.\.255 values \(first: [\d.]+e\+3\d\)"):  # interpolated
        pairs[i]
    frames[2][60, 80, 1] = 100.0
    assert pairs[i]["exemplar"].dtype == torch.float32  # clean float frames still make pairs


# ------------------------------------------------ the TraX server survives its clients
def trax_server(*args: str, env: dict | None = None) -> subprocess.Popen:
    """``siamtrack-trax bundle=exported/siamfc_mobilenetv2`` with its address space capped (a regression that spins
    and grows fails fast instead of taking the machine's memory)."""
    pytest.importorskip("trax", reason="optional TraX support (pip install 'siamtrack[trax]')")
    return subprocess.Popen([PYTHON, "-c", CAP + "from siamtrack.cli.trax import main; main()",
                             f"bundle={ROOT / 'exported/siamfc_mobilenetv2'}", "threads=1", *args], cwd=ROOT,
                            env={**os.environ, "PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": "1", **(env or {})},
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE)


def ended(server: subprocess.Popen, timeout: float = 60) -> tuple[int, str]:
    """The server's exit status and stderr, once it ended (killed after ``timeout``: a hang fails the test)."""
    try:
        server.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        server.kill()
        server.wait()
    err = server.stderr.read().decode()
    for stream in (server.stdin, server.stdout, server.stderr):
        if stream and not stream.closed:
            stream.close()
    return server.returncode, err


@pytest.mark.parametrize("sent, reason", [
    (b"@@TRAX:initialize \n", "the client closed the connection without sending quit"),  # the reviewers' printf
    (b"@@TRAX:initialize ", "the client closed the connection in the middle of an initialize message (18 bytes"),
    (b'@@TRAX:frame "file:///x.jpg" "1,2', "the client closed the connection in the middle of a frame message"),
])
def test_a_truncated_trax_message_then_eof_ends_the_session_in_one_line(sent, reason):
    server = trax_server()
    server.stdin.write(sent)
    server.stdin.close()
    code, err = ended(server)
    assert code == 1, (code, err)  # not -11 (SIGSEGV), not a MemoryError under the cap
    assert err.strip().splitlines()[-1] == f"siamtrack-trax: error: TraX connection failed: {reason}" or \
        err.strip().splitlines()[-1].startswith(f"siamtrack-trax: error: TraX connection failed: {reason}"), err
    assert "Traceback" not in err


def test_a_socket_client_that_resets_mid_message_ends_the_session(tmp_path):
    import socket
    import struct

    listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    listener.bind(("127.0.0.1", 0))
    listener.listen(1)
    listener.settimeout(60)
    server = trax_server(env={"TRAX_SOCKET": str(listener.getsockname()[1])})
    try:
        client, _ = listener.accept()
        hello = b""
        while not hello.endswith(b"\n"):
            hello += client.recv(4096)
        assert hello.startswith(b"@@TRAX:hello ")
        client.sendall(b'@@TRAX:initialize "file:///tmp/x.jpg" "1,2,')
        client.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
        client.close()  # SO_LINGER 0: a reset, not an orderly close
        code, err = ended(server)
    finally:
        listener.close()
    assert code == 1, err
    # The reset reaches the server as ECONNRESET, or as the end of the stream when the data was read first.
    assert re.search(r"siamtrack-trax: error: TraX connection failed: the (connection failed|client closed the "
                     r"connection) in the middle of an initialize message \(43 bytes of it received\)"
                     r"(: Connection reset by peer)?$", err.strip()), err


def test_a_stalled_or_oversized_trax_message_ends_the_session():
    server = trax_server("message_timeout_s=1")
    server.stdin.write(b'@@TRAX:frame "file:///x.jpg')
    server.stdin.flush()  # and then nothing, with the stream left open
    code, err = ended(server)
    assert code == 1 and "the client sent nothing for 1 s in the middle of a frame message" in err, err
    server = trax_server("max_message_mb=0.001")
    server.stdin.write(b'@@TRAX:frame "data:image/jpeg;base64,' + b"A" * 4096)
    server.stdin.flush()
    code, err = ended(server)
    assert code == 1 and "a frame message exceeds 1048 bytes (max_message_mb)" in err, err
    server = trax_server("max_message_mb=-1")
    code, err = ended(server)
    assert code == 1 and "max_message_mb=-1 must be a number > 0" in err


def test_the_framer_cuts_where_libtrax_is_between_messages():
    from siamtrack.cli.trax_guard import TraxFramer

    stream = (b"noise line\n"
              b'@@TRAX:initialize "file:///a b.jpg" "1,2,3,4" "name=x y"\n'
              b'@@TRAX:frame "line\nbreak in quotes" "esc \\" quote"\n'
              b"@@TRAX:bogus\nswallowed line\n"  # an unknown type: libtrax passes over the next line as well
              b'@@TRAX:frame "a"junk\n'  # text after a closing quote: passed over to the end of the line
              b"@@TRAX:quit \n")
    whole = TraxFramer(1 << 20)
    assert whole.feed(stream) == stream and whole.pending == 0 and whole.last_type == "quit"
    cuts, framer, sent = [], TraxFramer(1 << 20), b""
    for i in range(len(stream)):  # byte by byte: the same boundaries
        ready = framer.feed(stream[i:i + 1])
        sent += ready
        if ready:
            cuts.append(len(sent))
    assert sent == stream
    boundaries = [i + 1 for i in range(len(stream)) if stream[i:i + 1] == b"\n"]
    assert cuts == [b for b in boundaries if b not in (
        stream.index(b"break in quotes"),  # the newline inside the quotes is text
        stream.index(b"swallowed line"))]  # the newline after the unknown type only starts the passed-over line
    partial = TraxFramer(1 << 20)
    assert partial.feed(b'@@TRAX:frame "x') == b"" and partial.current_type == "frame" and partial.pending == 15
    with pytest.raises(ValueError, match="a frame message exceeds 16 bytes"):
        TraxFramer(16).feed(b'@@TRAX:frame "' + b"A" * 32)


# ------------------------------------------------ clear errors instead of tracebacks
def test_a_pysot_config_that_is_not_utf8_or_nested_too_deeply_is_named(tmp_path):
    from siamtrack.export.importers import WeightImportError
    from siamtrack.export.importers.pysot import read_config

    latin = tmp_path / "latin.yaml"
    latin.write_bytes('META_ARC: "siamrpn_alex_dwxcorr café"\n'.encode("latin-1"))
    with pytest.raises(WeightImportError, match=rf"pysot config {re.escape(str(latin))} is not UTF-8 text"):
        read_config(latin)
    deep = tmp_path / "deep.yaml"
    deep.write_text("META_ARC: " + "[" * 50_000 + "]" * 50_000 + "\n")
    with pytest.raises(WeightImportError, match=rf"pysot config {re.escape(str(deep))} is nested too deeply"):
        read_config(deep)


@pytest.mark.parametrize("retuned", ["yes", [1, 2], {"overrides": "window_influence=0.3"}])
def test_a_retuned_record_of_the_wrong_type_is_named(tmp_path, retuned):
    from siamtrack.export.retune import retune_bundle

    bundle = make_toy_bundle(tmp_path / "b", source={"retuned": retuned})
    with pytest.raises(BundleError, match=r"source\.retuned(\.overrides)? must be an object"):
        retune_bundle(bundle, tmp_path / "out", {"window_influence": 0.3})
    assert not (tmp_path / "out").exists()


def test_track_output_that_is_a_file_and_a_latin1_annotation_end_in_one_line(tmp_path):
    import cv2

    from siamtrack.data.readers import AnnotationError, parse_boxes

    clip = tmp_path / "clip"
    clip.mkdir()
    cv2.imwrite(str(clip / "0.png"), np.zeros((48, 64, 3), np.uint8))
    taken = tmp_path / "results.txt"
    taken.write_text("not a folder\n")
    proc = subprocess.run([PYTHON, "-m", "siamtrack.cli.track", f"bundle={make_toy_bundle(tmp_path / 'b')}",
                           f"input={clip}", "box=[5,5,20,20]", f"output={taken}", "show_progress=false"],
                          cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 1 and "Traceback" not in proc.stderr
    assert proc.stderr.strip().splitlines() == [f"error: output={taken} is a file, not a folder; give output= a "
                                                "folder (created if missing)"]
    assert taken.read_text() == "not a folder\n"
    gt = tmp_path / "groundtruth.txt"
    gt.write_bytes("1,2,3,4\n# Frühling\n".encode("latin-1"))
    with pytest.raises(AnnotationError, match=rf"{re.escape(str(gt))}: line 2: byte 0xfc is not UTF-8 text"):
        parse_boxes(gt)


def test_the_guard_hands_libtrax_a_quit_never_the_partial_message_and_stops_a_session_that_hangs(monkeypatch):
    import time

    import siamtrack.cli.trax_guard as guard_module

    monkeypatch.setattr(guard_module, "GRACE_S", 0.2)
    chunks = iter([b"@@TRAX:quit", b""])  # "quit" without its end of line: not a message libtrax may see
    exits: list[int] = []
    guard = guard_module.GuardedInput(lambda: next(chunks), lambda timeout: True, 1 << 20, 5.0,
                                      exit=exits.append).start()
    assert os.read(guard.read_fd, 100) == guard_module.QUIT
    deadline = time.monotonic() + 30
    while not exits and time.monotonic() < deadline:
        time.sleep(0.05)
    assert exits == [1]  # nobody ended the session within the grace time: the guard does
    assert guard.failure == "the client closed the connection in the middle of a TraX message (11 bytes of it received)"
