"""SiamRPN vs SiamFC on synthetic clips with aspect change, at the same training budget.

Trains both families with the same backbone width, steps, batch and optimiser
schedule, exports both as parity-checked bundles, and runs the two torch-free
runtimes over the same synthetic benchmark. Prints mean IoU, success AUC and
FPS on the sequences tagged ``aspect_change`` and on all of them.

SiamRPN trains with its recipe, ``experiment=siamrpn`` (the wide search-crop
shift, stronger scale and aspect changes between the frames so the regression
sees sizes to learn, target poses swapped between the frames in half the
pairs, every anchor labelled with no IoU ignore band and each target's best anchor
positive, every pair's positives weighted the same, a gradient-norm clip); SiamFC with
the data defaults. Both end their learning rate at ``--lr-end``.

With ``--pretrain-steps P`` both start from one shared SiamFC stage of ``P``
steps — the stand-in for the ImageNet backbone SiamRPN is always trained on,
which cannot be downloaded here: SiamFC continues from all of its weights,
SiamRPN from its backbone (``trainer.init_from``), each for ``--steps`` more,
so both have spent ``P + steps`` steps.

    flock /tmp/siamtrack_heavy.lock python scripts/compare_rpn_siamfc.py --steps 300 [--pretrain-steps 300]

Benchmark seed 0 is the default; held-out seeds re-evaluate bundles already
trained, on their aspect-change clips only, with a row per seed and one pooled::

    python scripts/compare_rpn_siamfc.py --siamfc-bundle OUT/bundles/siamfc --siamrpn-bundle OUT/bundles/siamrpn \
        --bench-seeds 0 1 2 3 --attribute-only --out OUT/held_out

On the project's 2-core AVX2 CPU a half-width AlexNet trains at about 10 pairs/s
in fp32, so 300 steps of batch 8 take about 4 to 5 minutes per family.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch

from siamtrack.data.sequences import synthetic_benchmark
from siamtrack.data.synthetic import SyntheticPairs
from siamtrack.engine.pipeline import RunRecord, train_export_evaluate
from siamtrack.eval import evaluate_trackers
from siamtrack.eval.metrics import aggregate, paired_bootstrap
from siamtrack.export.model_io import load_model
from siamtrack.logs import log_to_console
from siamtrack.runtime import load_tracker
from siamtrack.targets.anchors import AssignConfig, anchor_deltas, assign_targets, box_seeds

ROOT = Path(__file__).resolve().parents[1]
ATTRIBUTE = "aspect_change"


def train(family: str, name: str, steps: int, args: argparse.Namespace, extra: list[str],
          export: bool = True) -> RunRecord:
    """Train ``family`` (``siamrpn``: ``experiment=siamrpn``) for ``steps`` and, with ``export``, export it."""
    overrides = [
        "experiment=siamrpn" if family == "siamrpn" else f"model={family}",
        f"run_name=compare_{name}", f"seed={args.seed}",
        f"model.net.backbone.width={args.width}",
        f"trainer.max_steps={steps}", f"trainer.batch_size={args.batch_size}",
        "trainer.precision=fp32", "trainer.channels_last=true", f"trainer.num_workers={args.workers}",
        f"trainer.val_every={steps}", f"trainer.ckpt_every={steps}", "trainer.images_every=0",
        "trainer.device=cpu", f"trainer.progress={str(args.progress).lower()}", *extra,
    ]
    print(f"\n== {name}: {' '.join(overrides)}", flush=True)
    return train_export_evaluate(overrides, args.out, name=name, export=export)


def regression_gain(checkpoint: str | Path, num_pairs: int = 48) -> dict[str, float]:
    """How much of each regression target a SiamRPN checkpoint predicts, on held-out pairs.

    Least-squares slope of predicted on target ``(dx, dy, dw, dh)`` over the
    positive anchors of ``num_pairs`` generator pairs (seed 777, never trained
    on) with the RPN recipe's scale and aspect changes: 1 is a perfect
    regressor, 0 one that always returns the anchor. A size gain well below 1
    means the tracker's box size cannot follow the target (it drifts with the
    tracker's own estimate), whatever the classification does.
    """
    model, _ = load_model(checkpoint)
    model.eval()
    pairs = SyntheticPairs(seed=777, length=num_pairs, shift=32.0, negative_prob=0.0,
                           aspect={"prob": 1.0, "strength": 0.25}, scale={"prob": 1.0, "strength": 0.25})
    batch = {k: torch.stack([pairs[i][k] for i in range(num_pairs)]) for k in ("exemplar", "search", "box")}
    with torch.no_grad():
        cls, loc = model(batch["exemplar"], batch["search"])
    anchors = model.anchors.grid(cls.shape[-1], batch["search"].shape[-1] / 2.0)
    every_positive = AssignConfig(max_pos=10**6, num_samples=10**6)  # only positives carry regression targets
    labels, deltas = assign_targets(anchors, batch["box"], every_positive, box_seeds(batch["box"]))
    pos = labels == 1
    pred = anchor_deltas(loc)[pos].numpy()
    target = deltas[pos].numpy()
    return {name: float(np.polyfit(target[:, j], pred[:, j], 1)[0]) for j, name in enumerate(("dx", "dy", "dw", "dh"))}


def attribute_clips(sequences) -> list[int]:
    """Indices of the clips tagged :data:`ATTRIBUTE`."""
    return [i for i, s in enumerate(sequences) if ATTRIBUTE in s.attributes]


def summarise(results, sequences, seeds: list[int]) -> dict:
    """Per tracker: aggregate figures on the attribute subset and on all sequences.

    Args:
        results: ``evaluate_trackers`` output over ``sequences``.
        sequences: The clips of every benchmark seed, one seed after the other.
        seeds: The benchmark seed of each clip (same length as ``sequences``).

    Returns:
        ``{tracker: {subset label: figures}}``; with several seeds each seed's
        attribute subset gets its own row before the pooled ones.
    """
    subset = attribute_clips(sequences)
    groups = []
    if len(set(seeds)) > 1:
        groups += [(f"{ATTRIBUTE} s{seed}", [i for i in subset if seeds[i] == seed]) for seed in dict.fromkeys(seeds)]
    groups.append((ATTRIBUTE, subset))
    if len(subset) < len(sequences):  # with --attribute-only every clip is in the subset
        groups.append(("all", list(range(len(sequences)))))
    table = {}
    for name, res in results.items():
        rows = {}
        for label, idx in groups:
            if not idx:
                continue
            agg = aggregate([res.sequences[i] for i in idx])
            rows[label] = {"mean_iou": agg.mean_iou, "auc": agg.auc, "success_rate": agg.success_rate,
                           "cle": agg.cle, "fps": float(np.mean([res.runs[i].fps for i in idx])),
                           "num_sequences": len(idx)}
        table[name] = rows
    return table


def print_summary(table: dict) -> None:
    header = f"{'tracker':<10}{'subset':<20}{'seqs':>5}{'mean IoU':>10}{'AUC':>8}{'SR@0.5':>8}{'CLE px':>8}{'FPS':>8}"
    print("\n" + header + "\n" + "-" * len(header))
    for name, rows in table.items():
        for label, r in rows.items():
            print(f"{name:<10}{label:<20}{r['num_sequences']:>5}{r['mean_iou']:>10.3f}{r['auc']:>8.3f}"
                  f"{r['success_rate']:>8.3f}{r['cle']:>8.1f}{r['fps']:>8.1f}")


def paired_difference(results, sequences) -> dict[str, float]:
    """SiamRPN minus SiamFC mean IoU, clip by clip, on the attribute clips, with a bootstrap 95 % interval.

    Returns:
        :func:`siamtrack.eval.metrics.paired_bootstrap`'s ``mean``, ``low``,
        ``high``, ``wins`` (clips where SiamRPN is higher) and ``num_sequences``.
    """
    clips = attribute_clips(sequences)
    return paired_bootstrap([results["siamrpn"].sequences[i].mean_iou for i in clips],
                            [results["siamfc"].sequences[i].mean_iou for i in clips])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--steps", type=int, default=300, help="training steps of each family")
    ap.add_argument("--pretrain-steps", type=int, default=0,
                    help="steps of a shared SiamFC stage both families start from (0: both from scratch)")
    ap.add_argument("--batch-size", type=int, default=8)
    ap.add_argument("--width", type=float, default=0.5, help="AlexNet channel multiplier of both")
    ap.add_argument("--seed", type=int, default=0, help="training seed of both")
    ap.add_argument("--workers", type=int, default=1, help="DataLoader workers")
    ap.add_argument("--lr-end", type=float, default=1e-3,
                    help="final learning rate of both (experiment=siamrpn's; the default 1e-5 stalls the RPN loss)")
    ap.add_argument("--rpn", action="append", default=[], help="extra Hydra override for SiamRPN only")
    ap.add_argument("--siamfc", action="append", default=[], help="extra Hydra override for SiamFC only")
    ap.add_argument("--siamfc-bundle", type=Path, default=None,
                    help="evaluate this exported SiamFC bundle instead of training one (e.g. from an earlier run)")
    ap.add_argument("--siamrpn-bundle", type=Path, default=None,
                    help="evaluate this exported SiamRPN bundle instead of training one")
    ap.add_argument("--bench-seeds", type=int, nargs="+", default=[0],
                    help="benchmark seeds (0: the default benchmark; others are held out): a row per seed, "
                         "then all clips pooled")
    ap.add_argument("--attribute-only", action="store_true",
                    help=f"evaluate only the clips tagged {ATTRIBUTE} (no 'all' row then)")
    ap.add_argument("--num-sequences", type=int, default=30)
    ap.add_argument("--length", type=int, default=100)
    ap.add_argument("--threads", type=int, default=None, help="onnxruntime threads (default: all cores)")
    ap.add_argument("--out", type=Path, default=ROOT / "outputs" / "compare_rpn_siamfc")
    ap.add_argument("--progress", action="store_true", help="tqdm bars")
    args = ap.parse_args()
    log_to_console()  # siamtrack's messages (training, export), as the apps show them

    shared = [f"optim.lr_end={args.lr_end}"]
    fc_init, rpn_init, pre_seconds = [], [], 0.0
    if args.pretrain_steps:
        stage = train("siamfc", "pretrain_siamfc", args.pretrain_steps, args, shared, export=False)
        pre_seconds = stage.train_seconds
        fc_init = [f"trainer.init_from={stage.checkpoint}", 'trainer.init_prefixes=[""]']  # all of SiamFC's weights
        rpn_init = [f"trainer.init_from={stage.checkpoint}", "model.hooks.freeze_backbone.steps=100"]  # backbone only
    if args.siamfc_bundle is None:
        fc = train("siamfc", "siamfc", args.steps, args, [*shared, *fc_init, *args.siamfc])
        fc_bundle, fc_seconds = fc.bundle, fc.train_seconds
    else:
        fc_bundle, fc_seconds = args.siamfc_bundle, float("nan")
    if args.siamrpn_bundle is None:
        rpn = train("siamrpn", "siamrpn", args.steps, args, [*shared, *rpn_init, *args.rpn])
        rpn_bundle, rpn_seconds = rpn.bundle, rpn.train_seconds
        gain = regression_gain(rpn.checkpoint)
        print("siamrpn regression gain on held-out pairs (1 = perfect, 0 = the anchor): "
              + ", ".join(f"{k} {v:.2f}" for k, v in gain.items()), flush=True)
    else:
        rpn_bundle, rpn_seconds, gain = args.siamrpn_bundle, float("nan"), {}

    sequences, seeds = [], []
    for seed in args.bench_seeds:
        clips = synthetic_benchmark(seed=seed, num_sequences=args.num_sequences, length=args.length)
        clips = [c for c in clips if ATTRIBUTE in c.attributes or not args.attribute_only]
        print(f"benchmark seed {seed}: {len(clips)} clips x {args.length} frames, "
              f"{sum(ATTRIBUTE in c.attributes for c in clips)} tagged {ATTRIBUTE}", flush=True)
        sequences += clips
        seeds += [seed] * len(clips)
    if not attribute_clips(sequences):
        raise SystemExit(f"no clip of benchmark seeds {args.bench_seeds} is tagged {ATTRIBUTE}: "
                         "use more --num-sequences or other --bench-seeds")
    results = evaluate_trackers({
        "siamfc": lambda: load_tracker(fc_bundle, threads=args.threads),
        "siamrpn": lambda: load_tracker(rpn_bundle, threads=args.threads),
    }, sequences, progress=args.progress)
    table = summarise(results, sequences, seeds)
    print_summary(table)
    paired = paired_difference(results, sequences)
    print(f"\n{ATTRIBUTE} mean IoU, SiamRPN - SiamFC per clip: {paired['mean']:+.3f} "
          f"(95 % bootstrap interval {paired['low']:+.3f} .. {paired['high']:+.3f}; "
          f"SiamRPN higher on {paired['wins']} of {paired['num_sequences']} clips)")
    record = {"args": {k: str(v) for k, v in vars(args).items()},
              "train_seconds": {"pretrain_siamfc": pre_seconds, "siamfc": fc_seconds, "siamrpn": rpn_seconds},
              "siamrpn_regression_gain": gain, "results": table, "paired_difference": paired}
    args.out.mkdir(parents=True, exist_ok=True)  # nothing trained (both bundles given): not made yet
    (args.out / "results.json").write_text(json.dumps(record, indent=2) + "\n")
    print(f"\nresults in {args.out / 'results.json'}")


if __name__ == "__main__":
    main()
