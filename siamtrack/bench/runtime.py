"""``siamtrack-bench runtime``: tracking speed of bundles, the torch eager tracker alongside.

Every tracker (one onnxruntime tracker per bundle, plus the runtime's tracking
code on the PyTorch model of an explicitly given ``checkpoint=``; the bundle's
recorded source is never loaded on its own) follows the same synthetic clip at each
thread count; the trackers run round-robin, clip by clip, for ``rounds`` rounds
so all see the same machine load. Per frame the ``update`` call is timed: crop,
inference and post-processing. The bundles run on ``backend`` (onnxruntime unless
``backend=<name> backend_options={...}`` say otherwise, through the apps' helper
:func:`~siamtrack.runtime.settings.bundle_tracker_factory`). FLOPs per frame (from
``torch.utils.flop_counter`` on the search branch with the bundle's scale
count) against the matrix-product peak measured in the same run give the
fraction of the compute limit reached.
"""

from __future__ import annotations

import functools
from pathlib import Path
from typing import Any, Callable, Mapping

import numpy as np
import torch
from omegaconf import ListConfig
from torch.utils.flop_counter import FlopCounterMode

from siamtrack.bench.peak import matmul_peak_gflops, ort_int8_matmul_peak_gflops
from siamtrack.bench.report import format_table, write_json
from siamtrack.data.sequences import render_sequence
from siamtrack.engine.checkpoint import CheckpointError
from siamtrack.models.registry import UnsafeConfigError
from siamtrack.plugins import PluginError
from siamtrack.runtime import BundleError, BundleMeta, load_bundle_meta, load_tracker
from siamtrack.runtime.backends import backend_options
from siamtrack.runtime.loop import run_tracker
from siamtrack.runtime.settings import backend_settings, bundle_tracker_factory
from siamtrack.runtime.siamfc import ScoreMapParams

__all__ = ["frame_latencies", "search_flops_per_frame", "bench_runtime"]


def frame_latencies(tracker, seq) -> np.ndarray:
    """``[T - 1]`` seconds of each ``update`` (crop + inference + post-processing) over ``seq``."""
    run = run_tracker(tracker, (seq.frame(i) for i in range(len(seq))), seq.boxes[0], partial_on_error=False)
    return run.frame_seconds[1:]


def _crops_per_frame(meta: BundleMeta) -> int:
    return meta.params.scale_num if isinstance(meta.params, ScoreMapParams) else 1


def search_flops_per_frame(model: torch.nn.Module, meta: BundleMeta) -> float:
    """FLOPs of the search graph for one frame (``scale_num`` crops for score-map bundles)."""
    z_side, x_side = meta.geometry.exemplar_size, meta.geometry.search_size
    with torch.no_grad():
        kernels = model.template_branch(torch.zeros(1, 3, z_side, z_side))
        kernels = kernels if isinstance(kernels, tuple) else (kernels,)
        counter = FlopCounterMode(display=False)
        with counter:
            model.search_branch(torch.zeros(_crops_per_frame(meta), 3, x_side, x_side), *kernels)
    return float(counter.get_total_flops())


def _source_model(recorded: Mapping[str, Any] | None,
                  checkpoint: str | None) -> tuple[torch.nn.Module | None, str | None, str | None]:
    """The torch baseline's model from an explicitly given ``checkpoint``; ``(model, path, note)``.

    ``recorded`` is the bundle's ``source`` block (``None`` if it has none).

    ``bundle.json``'s ``source.checkpoint`` is never followed on its own: a
    bundle is data anyone can hand over, and its path could name any file. A
    given checkpoint is untrusted too and goes through the safe loader
    (:func:`~siamtrack.export.model_io.load_model`: plain data, registered
    network parts only). When the bundle records ``source.checkpoint_sha256``
    and the given file differs, the note says so.

    Raises:
        CheckpointError, UnsafeConfigError: for a bad or unsafe ``checkpoint``.
    """
    from siamtrack.export.model_io import load_model
    from siamtrack.runtime.bundle import sha256_file

    recorded = recorded or {}
    if not checkpoint:
        hint = f" (the bundle names {recorded['checkpoint']!r}; pass it if you trust it)" \
            if recorded.get("checkpoint") else ""
        return None, None, f"no torch baseline: pass checkpoint=<step_*.pt>{hint}"
    model, _ = load_model(checkpoint)
    note = None
    expected = recorded.get("checkpoint_sha256")
    if expected:
        actual = sha256_file(checkpoint)
        if actual != expected:
            note = (f"warning: checkpoint {checkpoint} has sha256 {actual[:12]}..., the bundle was exported from "
                    f"{expected[:12]}...: the torch baseline is another network than the bundle's")
    return model.eval(), str(checkpoint), note


def _bundle_trackers(opts, threads: int) -> Callable[[str], Any]:
    """``bundle -> a fresh tracker`` on the backend of ``opts`` (a new backend per tracker, as each round times).

    The thread count of the sweep goes to a backend that takes ``threads`` (onnxruntime); torch's own
    count is set for every backend.
    """
    backend, options = opts.get("backend") or "onnxruntime", opts.get("backend_options")
    takes = backend_options(backend)
    sweep = threads if takes is None or "threads" in takes else None
    return lambda bundle: bundle_tracker_factory(bundle, backend, options, threads=sweep)()


def _profile(bundle: str, seq, threads: int, make: Callable[[str], Any], lines: int = 28) -> str | None:
    """pyinstrument's call tree of one pass of ``bundle``'s tracker over ``seq`` (top ``lines`` lines)."""
    try:
        from pyinstrument import Profiler
    except ImportError:
        print("profile=true needs pyinstrument (pip install pyinstrument, or the dev extra)")
        return None
    tracker = make(bundle)
    profiler = Profiler(interval=0.0005)
    profiler.start()
    frame_latencies(tracker, seq)
    profiler.stop()
    text = "\n".join(profiler.output_text(unicode=False, color=False, show_all=False).splitlines()[:lines])
    print(f"\nprofile of {Path(bundle).name} at {threads} thread(s), {len(seq) - 1} frames:\n{text}")
    return text


def bench_runtime(cfg) -> dict[str, Any]:
    """Time the bundles of ``cfg.cli`` (bundle, checkpoint, threads, frames, rounds, clip_seed, torch, profile, out)."""
    opts = cfg.cli
    raw = opts.bundle
    bundles = [str(b) for b in (raw if isinstance(raw, ListConfig) else [raw]) if b]
    if not bundles:
        raise SystemExit("usage: siamtrack-bench runtime bundle=exported/<name> (or bundle=[a,b]) "
                         "[threads=[1,2]] [frames=60] [rounds=3] [checkpoint=<pt>]")
    try:
        metas = {b: load_bundle_meta(b) for b in bundles}
        backend, _ = backend_settings(opts.get("backend") or "onnxruntime", opts.get("backend_options"))
    except (BundleError, ValueError) as exc:  # a bad bundle; an unknown backend or option of it
        raise SystemExit(f"error: {exc}") from exc
    engine = "ort" if backend == "onnxruntime" else backend
    first = metas[bundles[0]]
    try:
        model, source, note = _source_model(first.source, opts.checkpoint) if opts.torch else (None, None, None)
    except (CheckpointError, UnsafeConfigError, PluginError, KeyError) as exc:
        raise SystemExit(f"error: checkpoint={opts.checkpoint}: {exc}") from exc
    if note:
        print(note)
    seq = render_sequence(seed=int(opts.clip_seed), index=0, length=int(opts.frames) + 1,
                          frame_size=tuple(int(v) for v in opts.frame_size))
    flops = search_flops_per_frame(model, first) if model is not None else None
    rows = []
    for threads in [int(t) for t in opts.threads]:
        torch.set_num_threads(threads)
        bundle_tracker = _bundle_trackers(opts, threads)
        makers: dict[str, Callable[[], Any]] = {
            f"{Path(b).name} ({metas[b].precision_label} {engine})": functools.partial(bundle_tracker, b)
            for b in bundles}
        precision_of = {f"{Path(b).name} ({metas[b].precision_label} {engine})": metas[b].precision_label
                        for b in bundles}
        if model is not None:
            makers["torch eager (fp32)"] = lambda: load_tracker(bundles[0], backend="torch", model=model)
            precision_of["torch eager (fp32)"] = "fp32"
        lat: dict[str, list[np.ndarray]] = {name: [] for name in makers}
        for _ in range(int(opts.rounds)):
            for name, make in makers.items():
                lat[name].append(frame_latencies(make(), seq))
        peak_fp32 = matmul_peak_gflops(torch.float32)
        # The int8 ceiling is only needed (and only worth its seconds) when an int8 bundle is timed.
        any_int8 = "int8" in precision_of.values()
        peak_int8 = ort_int8_matmul_peak_gflops(threads) if any_int8 else None
        torch_fps = None
        for name in makers:
            arr = np.concatenate(lat[name])
            fps = float(1.0 / arr.mean())
            int8 = precision_of[name] == "int8"
            row = {"threads": threads, "tracker": name, "median_ms": 1e3 * float(np.median(arr)),
                   "p90_ms": 1e3 * float(np.percentile(arr, 90)), "fps": fps,
                   "peak_gflops": peak_int8 if int8 else peak_fp32}
            if flops is not None:
                row["gflops"] = flops * fps / 1e9
                row["fraction_of_peak"] = row["gflops"] / row["peak_gflops"]
            if name.startswith("torch"):
                torch_fps = fps
            rows.append(row)
        if torch_fps:
            for row in rows[-len(makers):]:
                row["x_torch"] = row["fps"] / torch_fps
    print(f"clip: {int(opts.frames)} frames {tuple(opts.frame_size)} (seed {opts.clip_seed}), "
          f"{_crops_per_frame(first)} search crop(s) per frame"
          + (f", {flops / 1e9:.2f} GFLOP per frame (search graph)" if flops else "")
          + f", {opts.rounds} rounds round-robin")
    print(format_table(rows, [("threads", "threads", "d"), ("tracker", "tracker", "s"),
                              ("median_ms", "median ms", ".1f"), ("p90_ms", "p90 ms", ".1f"), ("fps", "fps", ".1f"),
                              ("x_torch", "x torch", ".2f"), ("gflops", "GFLOP/s", ".1f"),
                              ("peak_gflops", "peak", ".0f"), ("fraction_of_peak", "of peak", ".1%")]))
    print("peak: torch fp32 matmul for fp32 trackers, onnxruntime MatMulInteger (u8 x s8) for int8 ones")
    most = max(int(t) for t in opts.threads)
    profile = _profile(bundles[0], seq, most, _bundle_trackers(opts, most)) if opts.profile else None
    record = {"command": "runtime", "profile": profile, "bundles": bundles, "backend": backend, "checkpoint": source,
              "checkpoint_note": note, "frames": int(opts.frames),
              "gflop_per_frame": None if flops is None else flops / 1e9, "rows": rows}
    write_json(opts.out, record)
    return record
