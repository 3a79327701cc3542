"""``siamtrack-bench train``: training-step throughput of a model family per precision.

For each variant (precision × memory format) the configured family's trainer is
built once and timed on the same pre-rendered batches (the generator is out of
the loop: ``siamtrack-bench data`` measures it). Variants run round-robin in
``rounds`` blocks so they see the same machine load; the figures are the sums
over the blocks. FLOPs per step (forward + backward) come from
``torch.utils.flop_counter`` on one fp32 step; achieved GFLOP/s is set against
a matrix-product peak measured in the same run at the variant's precision.
"""

from __future__ import annotations

import copy
import tempfile
import time
from typing import Any

import torch
from omegaconf import OmegaConf
from torch.utils.data import DataLoader
from torch.utils.flop_counter import FlopCounterMode

from siamtrack.bench.peak import matmul_peak_gflops
from siamtrack.bench.report import format_table, write_json

__all__ = ["variants_for", "bench_train", "loss_curves"]

_PEAK_DTYPE = {"fp32": torch.float32, "bf16": torch.bfloat16, "fp16": torch.float16}


def variants_for(precisions: list[str], memory_formats: list[bool], device: str) -> list[tuple[str, bool]]:
    """``(precision, channels_last)`` pairs to time; fp16 only where CUDA runs it."""
    out = []
    for p in precisions:
        if p == "fp16" and device != "cuda":
            print("skipping fp16: it needs CUDA (use bf16 on CPU)")
            continue
        out += [(p, cl) for cl in memory_formats]
    if ("fp32", False) not in out:
        out.insert(0, ("fp32", False))  # the baseline every ratio is relative to
    return out


def _trainer(cfg, precision: str, channels_last: bool, run_dir: str):
    from siamtrack.engine.build import build_trainer

    variant = copy.deepcopy(cfg)
    OmegaConf.update(variant, "trainer.precision", precision)
    OmegaConf.update(variant, "trainer.channels_last", channels_last)
    torch.manual_seed(0)
    return build_trainer(variant, run_dir)


def _flops_per_step(trainer, batch) -> float:
    counter = FlopCounterMode(display=False)
    with counter:
        trainer.train_step(batch)
    return float(counter.get_total_flops())


def loss_curves(cfg, precisions: list[str], steps: int, loader: DataLoader, run_dir: str) -> dict[str, list[float]]:
    """Losses of ``steps`` training steps per precision, same init and same batches (NCHW).

    Answers "does bf16 train like fp32?": each precision starts from the seed-0
    weights and sees the same sequence of distinct batches.
    """
    batches = [b for b, _ in zip(loader, range(steps))]
    curves = {}
    for p in precisions:
        trainer = _trainer(cfg, p, False, run_dir)
        curves[p] = [float(trainer.train_step(trainer.to_device(b))["loss"]) for b in batches]
    return curves


def bench_train(cfg) -> dict[str, Any]:
    """Time every variant of ``cfg.cli`` (precisions, channels_last, steps, rounds, out); print a table."""
    from hydra.utils import instantiate

    opts = cfg.cli
    precisions = list(opts.precisions)
    formats = [bool(v) for v in opts.channels_last]
    steps, rounds = int(opts.steps), max(1, int(opts.rounds))
    OmegaConf.set_struct(cfg, False)
    cfg.data.val = None
    OmegaConf.update(cfg, "trainer.progress", False)
    batch_size = int(cfg.trainer.batch_size)
    dataset = instantiate(cfg.data.train)
    loader = DataLoader(dataset, batch_size=batch_size, shuffle=False, num_workers=0)
    raw_batches = [b for b, _ in zip(loader, range(2))]
    with tempfile.TemporaryDirectory() as run_dir:
        first = _trainer(cfg, "fp32", False, run_dir)
        device = first.device.type
        variants = variants_for(precisions, formats, device)
        trainers = {v: (first if v == ("fp32", False) else _trainer(cfg, *v, run_dir)) for v in variants}
        batches = {v: [t.to_device(b) for b in raw_batches] for v, t in trainers.items()}
        flops = _flops_per_step(first, batches[("fp32", False)][0])
        for v, t in trainers.items():  # warm-up: allocator, oneDNN primitive caches, first-call overheads
            t.train_step(batches[v][0])
        seconds = dict.fromkeys(variants, 0.0)
        peaks = {p: [] for p in {v[0] for v in variants}}
        sync = torch.cuda.synchronize if device == "cuda" else (lambda: None)
        for r in range(rounds):
            n = steps // rounds + (r < steps % rounds)
            for v, t in trainers.items():
                sync()
                t0 = time.perf_counter()
                for i in range(n):
                    t.train_step(batches[v][i % len(batches[v])])
                sync()
                seconds[v] += time.perf_counter() - t0
            for p in peaks:
                peaks[p].append(matmul_peak_gflops(_PEAK_DTYPE[p], device=device))
        curve_steps = int(opts.curve_steps)
        curve_precisions = list(dict.fromkeys(p for p, _ in variants))  # fp32 first, then as asked
        curves = loss_curves(cfg, curve_precisions, curve_steps, loader, run_dir) if curve_steps else {}
    peak = {p: max(vals) for p, vals in peaks.items()}
    base = steps * batch_size / seconds[("fp32", False)]
    rows = []
    for (p, cl), s in seconds.items():
        pairs = steps * batch_size / s
        gflops = flops * steps / s / 1e9
        rows.append({"precision": p, "channels_last": cl, "pairs_per_s": pairs, "ratio": pairs / base,
                     "gflops": gflops, "peak_gflops": peak[p], "fraction_of_peak": gflops / peak[p]})
    family = cfg.model.get("family", "?")
    print(f"{family}: batch {batch_size}, exemplar {cfg.data.exemplar_size}, search {cfg.data.search_size}, "
          f"{flops / 1e9:.2f} GFLOP per step (fwd+bwd, fp32 count), device {device}, "
          f"torch threads {torch.get_num_threads()}, {steps} steps per variant in {rounds} interleaved rounds")
    print(format_table(rows, [("precision", "precision", "s"), ("channels_last", "channels_last", ""),
                              ("pairs_per_s", "pairs/s", ".2f"), ("ratio", "x fp32 NCHW", ".2f"),
                              ("gflops", "GFLOP/s", ".1f"), ("peak_gflops", "matmul peak", ".1f"),
                              ("fraction_of_peak", "of peak", ".1%")]))
    if curves:
        print(f"loss over {curve_steps} steps (same init, same batches):")
        for p, values in curves.items():
            print(f"  {p:>5}: " + " ".join(f"{x:.3f}" for x in values))
    record = {"command": "train", "loss_curves": curves, "family": family, "batch_size": batch_size,
              "exemplar_size": int(cfg.data.exemplar_size), "search_size": int(cfg.data.search_size),
              "gflop_per_step": flops / 1e9, "steps": steps, "rounds": rounds, "device": device,
              "torch_threads": torch.get_num_threads(), "rows": rows}
    write_json(opts.out, record)
    return record
