"""ALTO vs SiamFC on the same budget, the same synthetic pairs and the same benchmark.

Both runs go through :func:`siamtrack.engine.pipeline.train_export_evaluate` on composed
configs that differ only in the model group (``model=siamfc`` vs
``model=alto`` plus its task settings): same seed (so G starts from SiamFC's
very weights), same pairs in the same order, same steps and schedule. Each
checkpoint is exported (ALTO: G only) and both bundles run one-pass on
:func:`siamtrack.data.sequences.synthetic_benchmark`.

Usage (heavy: wrap it in the shared lock):
  flock /tmp/siamtrack_heavy.lock python scripts/compare_alto_siamfc.py --steps 250
  ... --alto model.task.mse_weight=0.5 model.hooks.adv_start.step=50   # extra ALTO overrides
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import torch

from siamtrack.data.sequences import synthetic_benchmark
from siamtrack.engine.pipeline import train_export_evaluate
from siamtrack.eval import print_table
from siamtrack.logs import log_to_console

ROOT = Path(__file__).resolve().parents[1]
BENCH = dict(seed=0, num_sequences=8, length=60)
# ALTO's side of the budget: a quarter-width D judging 127-pixel patches resampled to 64 pixels
# (Table 3.2's full-width D on 127 patches costs more than the half-width G on this CPU).
ALTO_DEFAULTS = ("model.task.discriminator.width=0.25", "model.task.patch_resolution=64")


def overrides_for(model: str, name: str, steps: int, width: float, extra: list[str]) -> list[str]:
    return [f"model={model}", f"run_name={name}", f"model.net.backbone.width={width}",
            f"trainer.max_steps={steps}", "trainer.precision=fp32", "trainer.channels_last=true",
            "trainer.val_every=0", "trainer.ckpt_every=0", "trainer.images_every=0", "trainer.device=cpu",
            *extra]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=250)
    parser.add_argument("--width", type=float, default=0.5, help="AlexNet width of SiamFC and of ALTO's G")
    parser.add_argument("--threads", type=int, default=1, help="torch intra-op threads (the loader uses a worker)")
    parser.add_argument("--alto", nargs="*", default=[], help="extra overrides for the ALTO run only")
    parser.add_argument("--common", nargs="*", default=[], help="extra overrides for both runs")
    parser.add_argument("--num-sequences", type=int, default=BENCH["num_sequences"])
    parser.add_argument("--length", type=int, default=BENCH["length"])
    parser.add_argument("--out", type=Path, default=ROOT / "outputs" / "compare_alto_siamfc")
    args = parser.parse_args()
    log_to_console()  # siamtrack's messages (training, export), as the apps show them
    torch.set_num_threads(args.threads)
    bench = {**BENCH, "num_sequences": args.num_sequences, "length": args.length}

    runs = {"siamfc": ("siamfc", list(args.common)),
            "alto": ("alto", [*ALTO_DEFAULTS, *args.common, *args.alto])}
    sequences = synthetic_benchmark(**bench)
    summary: dict[str, dict] = {}
    results = {}
    for name, (model, extra) in runs.items():
        run = train_export_evaluate(overrides_for(model, f"compare_{name}", args.steps, args.width, extra), args.out,
                                    name=name, benchmarks={"synthetic": sequences}, progress=True)
        results[name] = run.results["synthetic"]
        summary[name] = {"overrides": [f"model={model}", *extra], "train_seconds": run.train_seconds,
                         "pairs_per_s": args.steps * run.config["trainer"]["batch_size"] / run.train_seconds,
                         "val_before": run.initial, "val_after": run.final, "task": run.config["model"]["task"]}

    print(f"\none-pass on synthetic_benchmark({bench}), {args.steps} steps, AlexNet width {args.width}:")
    print_table(results)
    print(f"{'tracker':<8} {'AUC':>7} {'P@20':>7} {'mIoU':>7}")
    for name, res in results.items():
        agg = res.aggregate
        summary[name].update(auc=agg.auc, precision20=agg.precision20, mean_iou=agg.mean_iou)
        print(f"{name:<8} {agg.auc:7.3f} {agg.precision20:7.3f} {agg.mean_iou:7.3f}")
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "summary.json").write_text(json.dumps({"bench": bench, "steps": args.steps, "width": args.width,
                                                       "runs": summary}, indent=2, default=str) + "\n")
    print(f"summary in {args.out / 'summary.json'}")


if __name__ == "__main__":
    main()
