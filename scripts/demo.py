"""The README's main job: train the demo tracker, export it, track a clip, evaluate on three benchmarks.

Steps (each prints what it did):
  1. ``siamtrack-train experiment=demo``: the demo recipe (ImageNet MobileNetV2, a trained adjust layer)
     (``configs/experiment/demo.yaml``; docs/recipes.md says how it was chosen),
     with the held-out validation metric before and after training;
  2. ``siamtrack-export`` of the trained checkpoint (parity-checked);
  3. ``siamtrack-track`` on a synthetic clip written to disk as frames;
  4. one-pass evaluation on the synthetic benchmark, the photo benchmark's
     ``eval`` split (photographs no training recipe uses) and the real-video
     benchmark's ``eval`` split (camera footage; ``siamtrack-data fetch
     realvideo``): the trained bundle vs template matching (NCC) and OpenCV's
     MIL (and OpenCV's TrackerNano when ``$SIAMTRACK_NANOTRACK_DIR`` names its
     model folder), with the per-clip paired bootstrap interval of each
     difference, plots and JSON.

Usage: ``python scripts/demo.py [extra siamtrack-train overrides...]``; ``python scripts/demo.py --evaluate
BUNDLE`` prints step 4's tables for any bundle (e.g. a shipped one under ``exported/``).
"""

from __future__ import annotations

import functools
import shutil
import subprocess
import sys
from collections.abc import Callable, Mapping
from pathlib import Path

import cv2
import numpy as np

from siamtrack.logs import log_to_console

ROOT = Path(__file__).resolve().parents[1]
RUN = ROOT / "runs" / "demo"
EXPORTED = ROOT / "exported"
OUT = ROOT / "outputs" / "demo"
#: The benchmarks of the demo's table (and of ``scripts/learning_curve.py``); seeds and splits never used for tuning.
BENCHMARKS = {
    "synthetic": dict(seed=0, num_sequences=12, length=80),
    "photos": dict(split="eval", seed=0, num_sequences=24, length=50),
    "realvideo": dict(split="eval"),
}
#: The baselines every trained tracker is compared with.
BASELINES = {"ncc": "ncc template matching", "mil": "opencv mil"}
#: Environment variable naming NanoTrack v2's model folder (backbone.onnx, head.onnx): OpenCV's TrackerNano is
#: then measured beside the baselines (a reference trained on real video; never a training signal).
NANOTRACK_ENV = "SIAMTRACK_NANOTRACK_DIR"
NANOTRACK = "opencv nanotrack"


def cli(module: str, *args: str) -> None:
    """Run a siamtrack console app in a subprocess, streaming its output; stop on failure."""
    cmd = [sys.executable, "-m", module, *args]
    print(f"\n$ siamtrack-{module.rsplit('.', 1)[1]} {' '.join(args)}", flush=True)
    if subprocess.call(cmd, cwd=ROOT) != 0:
        sys.exit(f"demo: {module} failed")


def benchmark_sequences(name: str) -> list:
    """The clips of benchmark ``name`` in :data:`BENCHMARKS`."""
    from siamtrack.data.registry import READERS
    from siamtrack.data.sequences import photo_benchmark, synthetic_benchmark

    if name == "realvideo":
        return READERS["realvideo"](**BENCHMARKS[name])
    make = {"synthetic": synthetic_benchmark, "photos": photo_benchmark}[name]
    return make(**BENCHMARKS[name])


def baseline_factories() -> dict[str, Callable]:
    """Display name -> factory of each baseline in :data:`BASELINES`."""
    import os

    from siamtrack.eval.baselines import make_baseline

    factories = {label: functools.partial(make_baseline, key) for key, label in BASELINES.items()}
    if os.environ.get(NANOTRACK_ENV):
        factories[NANOTRACK] = functools.partial(make_baseline, "nanotrack", model_dir=os.environ[NANOTRACK_ENV])
    return factories


def per_clip_auc(result) -> np.ndarray:
    """``[N]`` one-pass AUC of each clip of a :class:`~siamtrack.eval.runner.BenchmarkResult`."""
    return np.array([s.auc for s in result.sequences], dtype=np.float64)


def paired_lines(results: Mapping, trained: str) -> list[str]:
    """``trained`` minus each baseline and minus the better of NCC and MIL (and minus NanoTrack when measured),
    per-clip paired bootstrap 95 % intervals."""
    from siamtrack.eval.metrics import paired_bootstrap

    mine = per_clip_auc(results[trained])
    others = {name: per_clip_auc(results[name]) for name in BASELINES.values() if name in results}
    best = max(others, key=lambda n: others[n].mean())
    if NANOTRACK in results:
        others[NANOTRACK] = per_clip_auc(results[NANOTRACK])
    lines = []
    for name, auc in [*others.items(), (f"better baseline ({best})", others[best])]:
        p = paired_bootstrap(mine, auc)
        lines.append(f"  {trained} - {name}: AUC {p['mean']:+.3f} [{p['low']:+.3f}, {p['high']:+.3f}] "
                     f"(higher on {p['wins']:.0f} of {len(mine)} clips)")
    return lines


def evaluate_bundle(bundle: Path, label: str, out: Path, extra: dict | None = None) -> dict:
    """The demo's table for ``bundle``: every benchmark, the baselines beside it, paired intervals printed last.

    Writes ``out/<benchmark>/`` (plots, ``results.json``) and returns benchmark -> results.
    """
    from siamtrack.eval import evaluate_trackers, print_table, save_json, save_plots
    from siamtrack.runtime import load_tracker

    summary, everything = [], {}
    for name in BENCHMARKS:
        print(f"\none-pass evaluation on the {name} benchmark {BENCHMARKS[name]}", flush=True)
        trackers = {label: functools.partial(load_tracker, bundle), **baseline_factories()}
        # all at once, a thread each: MIL (one core) runs beside the bundle; same boxes, shared-CPU fps
        results = evaluate_trackers(trackers, benchmark_sequences(name), workers=len(trackers))
        print_table(results)
        save_plots(results, out / name)
        save_json(results, out / name / "results.json",
                  extra={"benchmark": {"name": name, **BENCHMARKS[name]}, "bundle": str(bundle), **(extra or {})})
        summary += [f"{name} ({len(results[label].sequences)} clips):", *paired_lines(results, label)]
        everything[name] = results
    print("\n(FPS above: the trackers ran at once, sharing the CPU; `make bench BUNDLE=...` times a bundle alone)")
    print("\nper-clip paired differences, bootstrap 95 % intervals:")
    print("\n".join(summary))
    return everything


def main() -> None:
    log_to_console()  # messages of the library code run here (evaluation), as the apps show them
    if sys.argv[1:2] == ["--evaluate"]:  # python scripts/demo.py --evaluate BUNDLE: only the evaluation tables
        if len(sys.argv) != 3:
            sys.exit("usage: python scripts/demo.py --evaluate <bundle folder>")
        bundle = Path(sys.argv[2])
        evaluate_bundle(bundle, bundle.name, OUT / "eval_bundles" / bundle.name)
        return
    shutil.rmtree(RUN, ignore_errors=True)
    cli("siamtrack.cli.train", "experiment=demo", *sys.argv[1:])
    from siamtrack.engine.checkpoint import find_latest

    ckpt = find_latest(RUN / "checkpoints")
    cli("siamtrack.cli.export", f"checkpoint={ckpt}", f"output={EXPORTED / 'demo'}")

    from siamtrack.data.sequences import render_sequence

    clip = render_sequence(seed=2026, index=0, length=120)
    frames_dir = OUT / "clip"
    shutil.rmtree(frames_dir, ignore_errors=True)
    frames_dir.mkdir(parents=True)
    for i in range(len(clip)):
        cv2.imwrite(str(frames_dir / f"{i:05d}.jpg"), clip.frame(i), [cv2.IMWRITE_JPEG_QUALITY, 95])
    box = ",".join(f"{v:.1f}" for v in clip.boxes[0])
    cli("siamtrack.cli.track", f"bundle={EXPORTED / 'demo'}", f"input={frames_dir}", f"box=[{box}]",
        f"output={OUT / 'track'}")

    evaluate_bundle(EXPORTED / "demo", "demo (trained)", OUT / "eval", {"checkpoint": str(ckpt)})
    print(f"plots and results.json in {OUT / 'eval'}/<benchmark>; tracked video in {OUT / 'track'}")


if __name__ == "__main__":
    main()
