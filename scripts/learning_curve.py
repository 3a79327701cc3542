"""Time to accuracy: one-pass AUC on the demo's two benchmarks against training wall minutes.

Trains the demo recipe (``experiment=demo`` plus any overrides) once per seed,
with a checkpoint every ``max_steps / points`` steps, exports every checkpoint
(parity-checked, ``search_size`` 255 as ``siamtrack-export``), evaluates each on
the demo's synthetic benchmark and the photo benchmark's ``eval`` split next to
NCC and MIL, and writes ``curve.json``, ``curve.md`` (the table) and
``curve.png``. Minutes are the trainer's own wall clock in the step loop
(``train_seconds`` in each checkpoint: data loading, forward/backward and the
checkpoint writes on this machine's CPU, the initial validation excluded).

The points are checkpoints of one run, so the learning rate at an early point
is mid-schedule: a run whose whole schedule fits that budget would do at least
as well, so the curve is a lower bound on the accuracy at each budget.

Usage::

    python scripts/learning_curve.py                       # 5 points, seeds 0 and 1
    python scripts/learning_curve.py --seeds 0 --points 6 -- trainer.max_steps=2000
    python scripts/learning_curve.py --reuse               # keep runs/bundles already under --out
    python scripts/learning_curve.py --train-only          # train now (quiet machine), evaluate later with --reuse

Heavy (minutes per seed): run it under ``flock /tmp/siamtrack_heavy.lock``.
"""

from __future__ import annotations

import argparse
import functools
import json
import shutil
import sys
from pathlib import Path

import numpy as np

from siamtrack.logs import log_to_console

from demo import BASELINES, BENCHMARKS, baseline_factories, benchmark_sequences

ROOT = Path(__file__).resolve().parents[1]


def cpu_name() -> str:
    """``"<CPU model>, <N> cores"`` from :func:`siamtrack.bench.report.machine_info` (the benches' own record)."""
    from siamtrack.bench.report import machine_info

    info = machine_info()
    return f"{info['cpu']}, {info['cpu_count']} cores"


def train_seed(seed: int, overrides: list[str], points: int, out: Path, reuse: bool) -> list[Path]:
    """Train the recipe for ``seed`` with ``points`` evenly spaced checkpoints; their paths, in step order."""
    from siamtrack.configs import compose_config
    from siamtrack.engine.build import build_trainer

    run_dir = out / "runs" / f"seed{seed}"
    recipe = ["experiment=demo", *overrides, f"seed={seed}"]
    steps = int(compose_config("train", recipe).trainer.max_steps)
    if steps % points:
        sys.exit(f"learning_curve: trainer.max_steps={steps} is not a multiple of --points {points}")
    cfg = compose_config("train", [*recipe, f"trainer.ckpt_every={steps // points}", "trainer.val_every=0",
                                   "trainer.images_every=0", "trainer.progress=false"])
    wanted = [run_dir / "checkpoints" / f"step_{steps * (i + 1) // points:08d}.pt" for i in range(points)]
    if reuse and all(p.is_file() for p in wanted):
        print(f"seed {seed}: reusing {run_dir}")
    else:
        print(f"seed {seed}: training {steps} steps in {run_dir}", flush=True)
        shutil.rmtree(run_dir, ignore_errors=True)  # no checkpoints of an earlier curve beside this run's
        trainer = build_trainer(cfg, str(run_dir))
        trainer.command = " ".join(["python scripts/learning_curve.py --", *overrides, f"seed={seed}"])
        trainer.fit()
    return wanted


def evaluate_checkpoint(checkpoint: Path, bundle: Path, reuse: bool) -> dict:
    """Export ``checkpoint`` to ``bundle`` and return its step, minutes and per-benchmark per-clip AUC."""
    from siamtrack.configs import compose_config
    from siamtrack.eval import evaluate_trackers
    from siamtrack.export.bundle_from_checkpoint import export_checkpoint
    from siamtrack.runtime import load_tracker

    cached = bundle / "curve_point.json"
    if reuse and cached.is_file():
        return json.loads(cached.read_text())
    # As siamtrack-export (and so make demo) exports: its configured tracking search size (255), not the
    # training crop (191), which tracks differently. bundle.json's source: the checkpoint's step and minutes.
    meta, _ = export_checkpoint(checkpoint, bundle, search_size=int(compose_config("export").search_size))
    point = {"step": meta.source["step"], "minutes": meta.source["train_seconds"] / 60.0, "auc": {}}
    for name in BENCHMARKS:
        result = evaluate_trackers({"bundle": functools.partial(load_tracker, bundle)}, benchmark_sequences(name),
                                   progress=False, detection=None)["bundle"]
        point["auc"][name] = [float(s.auc) for s in result.sequences]
    cached.write_text(json.dumps(point))
    return point


def evaluate_baselines(out: Path, reuse: bool) -> dict[str, dict[str, list[float]]]:
    """Per-benchmark, per-baseline per-clip AUC (cached in ``out/baselines.json``)."""
    from siamtrack.eval import evaluate_trackers

    path = out / "baselines.json"
    if reuse and path.is_file():
        return json.loads(path.read_text())
    scores = {}
    for name in BENCHMARKS:
        results = evaluate_trackers(baseline_factories(), benchmark_sequences(name), progress=False, detection=None)
        scores[name] = {label: [float(s.auc) for s in r.sequences] for label, r in results.items()}
    path.write_text(json.dumps(scores))
    return scores


def table(curve: dict[int, list[dict]], baselines: dict, cpu: str) -> str:
    """The Markdown table: one row per point (mean minutes over seeds), AUC per seed and mean per benchmark."""
    seeds = sorted(curve)
    head = "| point | steps | minutes | " + " | ".join(
        f"{b} AUC ({' / '.join(f's{s}' for s in seeds)}) | {b} mean" for b in BENCHMARKS) + " |"
    lines = [f"Demo recipe learning curve on {cpu} (one-pass AUC; minutes = training wall time).", "",
             head, "|" + "---|" * (3 + 2 * len(BENCHMARKS))]
    for i in range(len(curve[seeds[0]])):
        pts = [curve[s][i] for s in seeds]
        cells = [str(i + 1), str(pts[0]["step"]), f"{np.mean([p['minutes'] for p in pts]):.1f}"]
        for b in BENCHMARKS:
            per_seed = [float(np.mean(p["auc"][b])) for p in pts]
            cells += [" / ".join(f"{v:.3f}" for v in per_seed), f"{np.mean(per_seed):.3f}"]
        lines.append("| " + " | ".join(cells) + " |")
    for label in BASELINES.values():
        cells = [label, "", ""]
        for b in BENCHMARKS:
            cells += ["", f"{np.mean(baselines[b][label]):.3f}"]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def plot(curve: dict[int, list[dict]], baselines: dict, cpu: str, path: Path) -> None:
    """``curve.png``: AUC against minutes, one panel per benchmark, one line per seed, baselines dashed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(BENCHMARKS), figsize=(5 * len(BENCHMARKS), 3.8), sharey=True)
    for ax, b in zip(np.atleast_1d(axes), BENCHMARKS):
        for seed, pts in sorted(curve.items()):
            ax.plot([p["minutes"] for p in pts], [np.mean(p["auc"][b]) for p in pts], "o-", label=f"seed {seed}")
        for (label, auc), style in zip(baselines[b].items(), ("--", ":")):
            ax.axhline(float(np.mean(auc)), color="gray", linestyle=style, label=label)
        ax.set_title(f"{b} benchmark")
        ax.set_xlabel("training minutes")
        ax.grid(alpha=0.3)
    np.atleast_1d(axes)[0].set_ylabel("one-pass AUC")
    np.atleast_1d(axes)[-1].legend(loc="lower right", fontsize=8)
    fig.suptitle(f"demo recipe, {cpu}", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    ap.add_argument("--points", type=int, default=5, help="checkpoints per run (evenly spaced)")
    ap.add_argument("--out", type=Path, default=ROOT / "outputs" / "curve")
    ap.add_argument("--reuse", action="store_true", help="keep runs, bundles and baseline scores under --out")
    ap.add_argument("--train-only", action="store_true",
                    help="train every seed and stop: the minutes are only honest on an otherwise idle machine, "
                         "evaluation is not timed (run again with --reuse to evaluate)")
    ap.add_argument("overrides", nargs="*", help="siamtrack-train overrides after --, e.g. trainer.max_steps=2000")
    args = ap.parse_args()
    log_to_console()  # siamtrack's messages (training, export), as the apps show them
    if args.points < 1:
        sys.exit("learning_curve: --points must be at least 1")
    args.out.mkdir(parents=True, exist_ok=True)
    cpu = cpu_name()
    curve = {}
    runs = {seed: train_seed(seed, args.overrides, args.points, args.out, args.reuse) for seed in args.seeds}
    if args.train_only:
        print(f"trained {sorted(runs)} under {args.out / 'runs'}; evaluate with --reuse")
        return
    for seed, checkpoints in runs.items():
        curve[seed] = [evaluate_checkpoint(c, args.out / "bundles" / f"seed{seed}_{c.stem}", args.reuse)
                       for c in checkpoints]
    baselines = evaluate_baselines(args.out, args.reuse)
    text = table(curve, baselines, cpu)
    print("\n" + text)
    (args.out / "curve.md").write_text(text + "\n")
    (args.out / "curve.json").write_text(json.dumps({"cpu": cpu, "overrides": args.overrides, "benchmarks": BENCHMARKS,
                                                     "curve": curve, "baselines": baselines}, indent=1))
    plot(curve, baselines, cpu, args.out / "curve.png")
    print(f"\nwrote {args.out / 'curve.md'}, curve.json and curve.png")


if __name__ == "__main__":
    main()
