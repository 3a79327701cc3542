"""SiamFC vs SiamResNet22 vs SN−DN ensemble vs coarse-fine fusion at the same training budget.

Every family trains from scratch for the same number of steps of the same
batches (same data config and seed, same SGD schedule, fp32 + channels_last),
is exported as a parity-checked bundle, and is tracked by the unchanged
torch-free runtime over the same synthetic benchmark. Prints success AUC,
precision@20 px and runtime FPS per family, plus training time and the
held-out peak error.

    flock /tmp/siamtrack_heavy.lock python scripts/compare_scoremap_families.py --steps 250

"Same budget" means the same steps and pairs, not the same compute: the
ensemble runs two networks (about 2x the FLOPs of SiamFC per step and per
frame), fusion adds a 33x33 correlation. FPS comes from onnxruntime with
``--threads`` threads; absolute times on a shared CPU drift, so read ratios.
Re-running reuses the bundles it exported with the same settings (``--retrain`` to train again).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from siamtrack.data.sequences import synthetic_benchmark
from siamtrack.engine.pipeline import RunRecord, train_export_evaluate
from siamtrack.eval import evaluate_trackers, print_table, save_json
from siamtrack.eval.baselines import TemplateMatchingTracker
from siamtrack.logs import log_to_console

ROOT = Path(__file__).resolve().parents[1]
FAMILIES = ("siamfc", "siamresnet22", "ensemble", "fusion")


def train(family: str, args: argparse.Namespace, sequences) -> RunRecord:
    """Train, export and evaluate ``family`` (or reuse its finished bundle)."""
    width = args.resnet_width if family == "siamresnet22" else args.width
    overrides = [
        f"model={family}", f"run_name=compare_{family}", f"seed={args.seed}",
        f"model.net.backbone.width={width}",  # every family config names its backbone(s) here
        f"trainer.max_steps={args.steps}", f"trainer.batch_size={args.batch_size}",
        "trainer.precision=fp32", "trainer.channels_last=true", f"trainer.num_workers={args.workers}",
        "trainer.val_every=0", f"trainer.ckpt_every={args.steps}", "trainer.images_every=0",
        "trainer.device=cpu", f"trainer.progress={str(args.progress).lower()}",
        f"data.val.length={args.val_pairs}",
    ]
    print(f"\n== {family}: {' '.join(overrides)}", flush=True)
    return train_export_evaluate(overrides, args.out, name=family, benchmarks={"synthetic": sequences},
                                 reuse=not args.retrain, threads=args.threads, progress=args.progress)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--families", nargs="+", default=list(FAMILIES), choices=FAMILIES)
    ap.add_argument("--steps", type=int, default=250, help="training steps of every family")
    ap.add_argument("--batch-size", type=int, default=8)
    ap.add_argument("--width", type=float, default=0.5, help="AlexNet channel multiplier (SiamFC, ensemble, fusion)")
    ap.add_argument("--resnet-width", type=float, default=0.5,
                    help="CIResNet-22 channel multiplier (0.5: about the FLOPs of half-width AlexNet)")
    ap.add_argument("--seed", type=int, default=0, help="training seed (weights and batch order)")
    ap.add_argument("--workers", type=int, default=1, help="DataLoader workers")
    ap.add_argument("--val-pairs", type=int, default=64, help="held-out pairs for the peak-error check")
    ap.add_argument("--bench-seed", type=int, default=0)
    ap.add_argument("--num-sequences", type=int, default=8)
    ap.add_argument("--length", type=int, default=60)
    ap.add_argument("--threads", type=int, default=1, help="onnxruntime threads per tracker")
    ap.add_argument("--no-baseline", action="store_true", help="skip the NCC template-matching row")
    ap.add_argument("--retrain", action="store_true", help="train again even if its bundle exists")
    ap.add_argument("--out", type=Path, default=ROOT / "outputs" / "compare_scoremap")
    ap.add_argument("--progress", action="store_true", help="tqdm bars")
    args = ap.parse_args()
    log_to_console()  # siamtrack's messages (training, export), as the apps show them

    sequences = synthetic_benchmark(seed=args.bench_seed, num_sequences=args.num_sequences, length=args.length)
    print(f"\nbenchmark: synthetic, seed {args.bench_seed}, {len(sequences)} clips x {args.length} frames; "
          f"onnxruntime threads {args.threads}", flush=True)
    runs, results = {}, {}
    for family in args.families:
        run = train(family, args, sequences)
        geometry = run.meta.geometry
        print(f"{family}: bundle {run.bundle} (response {geometry.response_size}² at stride "
              f"{geometry.total_stride}); val {run.final}", flush=True)
        runs[family] = {"checkpoint": str(run.checkpoint), "bundle": str(run.bundle),
                        "train_seconds": run.train_seconds, "val": run.final}
        results[family] = run.results["synthetic"]
    if not args.no_baseline:
        results.update(evaluate_trackers({"ncc (reference)": TemplateMatchingTracker}, sequences,
                                         progress=args.progress))
    print_table(results)

    print(f"\n{'family':<14}{'steps':>7}{'train s':>9}{'val peak err px':>17}{'val within R':>14}")
    for family, run in runs.items():
        val = run["val"]
        print(f"{family:<14}{args.steps:>7}{run['train_seconds']:>9.0f}"
              f"{val.get('peak_error_px', float('nan')):>17.1f}{val.get('within_radius', float('nan')):>14.3f}")
    path = save_json(results, args.out / "results.json",
                     extra={"args": {k: str(v) for k, v in vars(args).items()}, "runs": runs})
    print(f"\nresults in {path}")


if __name__ == "__main__":
    main()
