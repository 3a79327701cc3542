"""siamtrack-bench: the commands run and report consistent figures (no speed is asserted)."""

import json
import subprocess

import pytest
import torch

from conftest import PYTHON, ROOT
from siamtrack.bench.peak import matmul_peak_gflops, ort_int8_matmul_peak_gflops
from siamtrack.bench.report import format_table
from siamtrack.bench.train import variants_for


def run(*args, env) -> subprocess.CompletedProcess:
    proc = subprocess.run([PYTHON, "-m", *args], cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, f"{args} failed:\n{proc.stdout[-2000:]}\n{proc.stderr[-3000:]}"
    return proc


def test_format_table_aligns_columns_and_leaves_missing_cells_blank():
    text = format_table([{"a": 1.234, "b": "x"}, {"a": 10.0}], [("a", "A", ".1f"), ("b", "name", "s")])
    lines = text.splitlines()
    assert lines[0] == "   A  name" and set(lines[1]) == {"-"}
    assert lines[2] == " 1.2     x" and lines[3] == "10.0      "


def test_peaks_are_positive_and_finite():
    assert 0 < matmul_peak_gflops(torch.float32, max_n=256) < 1e6
    assert 0 < ort_int8_matmul_peak_gflops(threads=1, n=128, repeats=1) < 1e6


def test_variants_always_include_the_fp32_nchw_baseline_and_skip_fp16_on_cpu(capsys):
    assert variants_for(["bf16"], [True], "cpu") == [("fp32", False), ("bf16", True)]
    assert variants_for(["fp32", "fp16"], [False, True], "cpu") == [("fp32", False), ("fp32", True)]
    assert "fp16" in capsys.readouterr().out
    assert ("fp16", True) in variants_for(["fp16"], [True], "cuda")


def test_bench_train_reports_every_variant(tmp_path, subprocess_env):
    out = tmp_path / "train.json"
    proc = run("siamtrack.cli.bench", "train", "experiment=tiny", "precisions=[fp32]", "channels_last=[false,true]",
               "steps=2", "rounds=2", "curve_steps=2", f"out={out}", env=subprocess_env)
    assert "x fp32 NCHW" in proc.stdout
    record = json.loads(out.read_text())
    rows = {(r["precision"], r["channels_last"]): r for r in record["rows"]}
    assert set(rows) == {("fp32", False), ("fp32", True)}
    assert rows[("fp32", False)]["ratio"] == pytest.approx(1.0)
    assert record["gflop_per_step"] > 0 and record["machine"]["cpu_count"] >= 1
    for r in rows.values():
        # GFLOP/s and pairs/s describe the same time: GFLOP/s = GFLOP per step * steps/s.
        assert r["gflops"] == pytest.approx(record["gflop_per_step"] * r["pairs_per_s"] / record["batch_size"])
        assert r["fraction_of_peak"] == pytest.approx(r["gflops"] / r["peak_gflops"])
    assert len(record["loss_curves"]["fp32"]) == 2


def test_bench_runtime_times_bundle_and_torch_tracker(tmp_path, subprocess_env):
    run("siamtrack.cli.train", "experiment=tiny", "trainer.max_steps=2", f"hydra.run.dir={tmp_path}/run",
        env=subprocess_env)
    run("siamtrack.cli.export", f"checkpoint={tmp_path}/run/checkpoints/step_00000002.pt", f"output={tmp_path}/b",
        env=subprocess_env)
    out = tmp_path / "runtime.json"
    # The torch baseline comes only from an explicit checkpoint (never from bundle.json's recorded source).
    proc = run("siamtrack.cli.bench", "runtime", f"bundle={tmp_path}/b", "threads=[1]", "frames=3", "rounds=1",
               "frame_size=[160,160]", "profile=true", f"out={out}",
               f"checkpoint={tmp_path}/run/checkpoints/step_00000002.pt", env=subprocess_env)
    assert "torch eager" in proc.stdout
    record = json.loads(out.read_text())
    names = [r["tracker"] for r in record["rows"]]
    assert names == ["b (fp32 ort)", "torch eager (fp32)"]
    torch_row = record["rows"][1]
    assert torch_row["x_torch"] == pytest.approx(1.0)
    assert record["gflop_per_frame"] > 0
    for r in record["rows"]:
        assert r["p90_ms"] >= r["median_ms"] > 0 and r["fps"] > 0
    assert "update" in record["profile"]  # the call tree starts at the tracker's update


def test_bench_data_prints_generator_and_training_rates(subprocess_env):
    proc = run("siamtrack.cli.bench", "data", "experiment=tiny", "pairs=4", "steps=1", "rounds=1", env=subprocess_env)
    lines = {line.split(":")[0]: line for line in proc.stdout.splitlines() if ":" in line}
    gen = float(lines["generator"].split()[1])
    train = float(lines["training"].split()[1])
    ratio = float(lines["ratio"].split()[1].rstrip("x"))
    workers = 1  # experiment=tiny sets trainer.num_workers=0, counted as one in-process worker
    assert gen > 0 and train > 0
    assert ratio == pytest.approx(workers * gen / train, rel=0.02)


def test_bench_runtime_times_the_bundles_on_the_backend_it_names(tmp_path, monkeypatch):
    from omegaconf import OmegaConf

    from siamtrack.bench.runtime import bench_runtime
    from siamtrack.runtime.backends import BACKENDS
    from test_backends import Strict
    from test_runtime_bundle import make_toy_bundle

    monkeypatch.setitem(BACKENDS, "strict", Strict)  # takes device=, not threads=
    bundle = make_toy_bundle(tmp_path / "b")
    opts = {"bundle": str(bundle), "checkpoint": None, "threads": [1], "frames": 2, "rounds": 1, "clip_seed": 7,
            "frame_size": [96, 96], "torch": False, "profile": False, "out": None, "backend": "strict",
            "backend_options": {"device": "dsp"}}
    record = bench_runtime(OmegaConf.create({"cli": opts}))
    assert record["backend"] == "strict" and [r["tracker"] for r in record["rows"]] == ["b (fp32 strict)"]
    with pytest.raises(SystemExit, match=r"error: unknown backend 'nope'; known backends: \["):
        bench_runtime(OmegaConf.create({"cli": {**opts, "backend": "nope"}}))
    with pytest.raises(SystemExit, match=r"error: backend 'strict' takes no option\(s\) \['colour'\]"):
        bench_runtime(OmegaConf.create({"cli": {**opts, "backend_options": {"colour": "red"}}}))
