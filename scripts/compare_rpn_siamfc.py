"""SiamRPN vs SiamFC on synthetic clips with aspect change, at the same training budget.

Trains both families from scratch with the same backbone width, steps, batch,
data and optimiser schedule (SiamRPN adds its own recipe: the wide search-crop
shift and a gradient-norm clip), exports both as parity-checked bundles, and
runs the two torch-free runtimes over the same synthetic benchmark. Prints
mean IoU, success AUC and FPS on the sequences tagged ``aspect_change`` and on
all of them.

    flock /tmp/siamtrack_heavy.lock python scripts/compare_rpn_siamfc.py --steps 300

On the project's 2-core AVX2 CPU a half-width AlexNet trains at about 10 pairs/s
in fp32, so 300 steps of batch 8 take about 4 minutes per family.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
from hydra import compose, initialize_config_dir

from siamtrack.cli._hydra import CONFIG_DIR
from siamtrack.cli.train import build_trainer
from siamtrack.data.sequences import synthetic_benchmark
from siamtrack.eval import evaluate_trackers
from siamtrack.eval.metrics import aggregate
from siamtrack.export.bundle_from_checkpoint import export_checkpoint
from siamtrack.runtime import load_tracker

ROOT = Path(__file__).resolve().parents[1]
ATTRIBUTE = "aspect_change"


def train_and_export(family: str, args: argparse.Namespace, extra: list[str]) -> tuple[Path, float]:
    """Train ``family`` for ``args.steps`` and export it; returns ``(bundle dir, training seconds)``."""
    run_dir = args.out / "runs" / family
    overrides = [
        f"model={family}", f"run_name=compare_{family}", f"seed={args.seed}",
        f"model.net.backbone.width={args.width}",
        f"trainer.max_steps={args.steps}", f"trainer.batch_size={args.batch_size}",
        "trainer.precision=fp32", "trainer.channels_last=true", f"trainer.num_workers={args.workers}",
        f"trainer.val_every={args.steps}", f"trainer.ckpt_every={args.steps}", "trainer.images_every=0",
        "trainer.device=cpu", f"trainer.progress={str(args.progress).lower()}", *extra,
    ]
    with initialize_config_dir(config_dir=CONFIG_DIR, version_base="1.3"):
        cfg = compose("train", overrides=overrides)
    print(f"\n== {family}: {' '.join(overrides)}", flush=True)
    start = time.perf_counter()
    result = build_trainer(cfg, str(run_dir)).fit()
    seconds = time.perf_counter() - start
    print(f"{family}: {args.steps} steps in {seconds:.0f} s; val {result['final']}", flush=True)
    bundle = args.out / "bundles" / family
    _, report = export_checkpoint(result["checkpoint"], bundle)
    print(f"{family}: exported to {bundle} (parity worst rel {report.worst_rel:.1e})", flush=True)
    return bundle, seconds


def summarise(results, sequences) -> dict:
    """Per tracker: aggregate figures on the attribute subset and on all sequences."""
    subset = [i for i, s in enumerate(sequences) if ATTRIBUTE in s.attributes]
    table = {}
    for name, res in results.items():
        rows = {}
        for label, idx in ((ATTRIBUTE, subset), ("all", list(range(len(sequences))))):
            agg = aggregate([res.sequences[i] for i in idx])
            rows[label] = {"mean_iou": agg.mean_iou, "auc": agg.auc, "success_rate": agg.success_rate,
                           "cle": agg.cle, "fps": float(np.mean([res.runs[i].fps for i in idx])),
                           "num_sequences": len(idx)}
        table[name] = rows
    return table


def print_summary(table: dict) -> None:
    header = f"{'tracker':<10}{'subset':<15}{'seqs':>5}{'mean IoU':>10}{'AUC':>8}{'SR@0.5':>8}{'CLE px':>8}{'FPS':>8}"
    print("\n" + header + "\n" + "-" * len(header))
    for name, rows in table.items():
        for label, r in rows.items():
            print(f"{name:<10}{label:<15}{r['num_sequences']:>5}{r['mean_iou']:>10.3f}{r['auc']:>8.3f}"
                  f"{r['success_rate']:>8.3f}{r['cle']:>8.1f}{r['fps']:>8.1f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--steps", type=int, default=300, help="training steps of each family")
    ap.add_argument("--batch-size", type=int, default=8)
    ap.add_argument("--width", type=float, default=0.5, help="AlexNet channel multiplier of both")
    ap.add_argument("--seed", type=int, default=0, help="training seed of both")
    ap.add_argument("--workers", type=int, default=1, help="DataLoader workers")
    ap.add_argument("--rpn-shift", type=float, default=64.0, help="SiamRPN's search-crop shift (pysot: 64)")
    ap.add_argument("--lr-end", type=float, default=1e-3,
                    help="final learning rate of both (the default 1e-5 stalls SiamRPN's sparse loss after ~200 steps)")
    ap.add_argument("--rpn-grad-clip", type=float, default=5.0,
                    help="SiamRPN's gradient-norm clip (its loss diverged without one at the higher final LR)")
    ap.add_argument("--rpn", action="append", default=[], help="extra Hydra override for SiamRPN only")
    ap.add_argument("--siamfc", action="append", default=[], help="extra Hydra override for SiamFC only")
    ap.add_argument("--bench-seed", type=int, default=0)
    ap.add_argument("--num-sequences", type=int, default=30)
    ap.add_argument("--length", type=int, default=100)
    ap.add_argument("--threads", type=int, default=None, help="onnxruntime threads (default: all cores)")
    ap.add_argument("--out", type=Path, default=ROOT / "outputs" / "compare_rpn_siamfc")
    ap.add_argument("--progress", action="store_true", help="tqdm bars")
    args = ap.parse_args()

    shared = [f"optim.lr_end={args.lr_end}"]
    fc_bundle, fc_seconds = train_and_export("siamfc", args, [*shared, *args.siamfc])
    rpn_bundle, rpn_seconds = train_and_export("siamrpn", args, [*shared, f"data.train.shift={args.rpn_shift}",
                                                                 f"trainer.grad_clip={args.rpn_grad_clip}", *args.rpn])

    sequences = synthetic_benchmark(seed=args.bench_seed, num_sequences=args.num_sequences, length=args.length)
    print(f"\nbenchmark: {len(sequences)} clips x {args.length} frames (seed {args.bench_seed}), "
          f"{sum(ATTRIBUTE in s.attributes for s in sequences)} tagged {ATTRIBUTE}", flush=True)
    results = evaluate_trackers({
        "siamfc": lambda: load_tracker(fc_bundle, threads=args.threads),
        "siamrpn": lambda: load_tracker(rpn_bundle, threads=args.threads),
    }, sequences, progress=args.progress)
    table = summarise(results, sequences)
    print_summary(table)
    record = {"args": {k: str(v) for k, v in vars(args).items()},
              "train_seconds": {"siamfc": fc_seconds, "siamrpn": rpn_seconds}, "results": table}
    (args.out / "results.json").write_text(json.dumps(record, indent=2) + "\n")
    print(f"\nresults in {args.out / 'results.json'}")


if __name__ == "__main__":
    main()
