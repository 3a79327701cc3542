"""Does the full synthetic generator teach tracking better than the spine's first one?

Trains the same half-width SiamFC with the same budget (seeds, steps, schedule)
on each row of :data:`GENERATORS`: ``data=synthetic_v1`` (the spine's first
generator), ``data=synthetic`` (the full generator), the full generator
with 30 % of its scenes in the first generator's plainer style, the full
generator with half its target poses swapped between the frames
(``swap_prob``), the full generator with each search crop sized from its
own box (``search_scale_from=search``), the full generator with its effects
faded in over the first half of training (``curriculum=0.5``) and the full
generator with SiamFC's tracking-time pairs (a clean exemplar, as the first
frame is at tracking time, and no negatives), and four one-group-off
ablations of the full generator (no image degradations; the first
generator's rigid poses; no occluders; no look-alike distractors); exports the
bundles and evaluates them, plus NCC template matching, one-pass on
``synthetic_benchmark(seed=1, num_sequences=12, length=80)`` in both renderer versions (1: the spine's renderer, which the first
generator also uses; 2: the full renderer). Prints the success AUCs (also
per attribute tag), and for each generator its per-clip AUC minus the first
generator's with a bootstrap 95 % interval (clips paired, AUCs averaged over
the training seeds), and writes ``results.json``.

With ``--seeds`` each generator trains once per training seed and the AUCs
are also averaged over the seeds: single runs at this budget differ by up to
0.065 AUC between seeds, more than the generators do; 12 clips decide little
(two lost clips moved one run by 0.06), so a held-out check wants more, e.g.
``--bench-seed 2 --num-sequences 24``.

Each run writes the per-clip AUCs to ``results.json`` as well, and
``--pool A/results.json B/results.json`` pools the clips of several runs (say
benchmark seeds 1 and 2) into one paired test without evaluating again.

Measured with AdamW, pooled over benchmark seeds 1 (12 clips) and 2 (24 clips),
full minus first generator per clip: at the demo's 400 steps (3 training seeds)
+0.001 (95 % -0.017 .. +0.020) on the spine's renderer and -0.016 (-0.039 ..
+0.005) on the full one; at ``--steps 1200`` (2 seeds, about 18 min per bundle
here) -0.010 (-0.047 .. +0.023) and +0.019 (-0.009 .. +0.046), the full
generator higher on all 4 seed x benchmark runs of the full renderer.

Every row trains with the demo's recipe (``experiment=demo``: AdamW). The
comparisons measured while the demo trained with SGD (the numbers in the data
options' docstrings and the earlier issue notes) are reproduced with
``--override optim=sgd``.

Usage (about 10 minutes per generator and seed on 2 CPU cores; run under the shared lock)::

    flock /tmp/siamtrack_heavy.lock python scripts/compare_generators.py --only v1 full --seeds 0 1 2
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from siamtrack.eval.metrics import aggregate_by_attribute, paired_bootstrap
from siamtrack.logs import log_to_console

ROOT = Path(__file__).resolve().parents[1]
#: label -> (run name, Hydra overrides). The rows after the second are options of the full generator.
GENERATORS = {
    "first generator (data=synthetic_v1)": ("v1", ["data=synthetic_v1"]),
    "full generator (data=synthetic)": ("full", ["data=synthetic"]),
    "full generator + 30% plain scenes": ("full_mix", ["data=synthetic", "data.train.simple_style_prob=0.3"]),
    "full generator + symmetric poses": ("full_swap", ["data=synthetic", "data.train.swap_prob=0.5"]),
    "full generator, search crop sized from its own box": ("full_own", ["data=synthetic",
                                                           "data.train.search_scale_from=search"]),
    "full generator, effects faded in over the first half": ("full_curr", ["data=synthetic",
                                                              "data.train.curriculum=0.5"]),
    "full generator, clean exemplars and no negatives": ("full_fc", ["data=synthetic",
                                                          "data.train.exemplar_effects=0.0",
                                                          "data.train.negative_prob=0.0"]),
    "full generator without image degradations (blur, noise, JPEG, greyscale)": (
        "full_noimg", ["data=synthetic", "data.train.blur.prob=0.0", "data.train.noise.prob=0.0",
                       "data.train.jpeg.prob=0.0", "data.train.grayscale_prob=0.0"]),
    "full generator with the first one's rigid poses (rotation 8 deg, no deformation)": (
        "full_rigid", ["data=synthetic", "data.train.rotation.strength=8.0", "data.train.deformation.prob=0.0"]),
    "full generator without occluders": ("full_noocc", ["data=synthetic", "data.train.occlusion.prob=0.0"]),
    "full generator without look-alike distractors": ("full_nodist", ["data=synthetic",
                                                       "data.train.distractors.prob=0.0"]),
}


def overrides_for(name: str, data_overrides: list[str], steps: int, width: float, seed: int) -> list[str]:
    """The training overrides of one row (recorded beside its bundle, so ``--reuse`` can check them)."""
    return ["experiment=demo", *data_overrides, f"run_name=compare_{name}", f"seed={seed}",
            f"model.net.backbone.width={width}", f"trainer.max_steps={steps}", "trainer.val_every=0",
            f"trainer.ckpt_every={steps}", "trainer.images_every=0", "trainer.progress=false"]


def print_attribute_table(by_tag: dict[str, dict[str, float]]) -> None:
    """Success AUC per attribute tag (columns, ``all`` first) for each tracker or seed mean (rows)."""
    tags = list(next(iter(by_tag.values())))
    print("success AUC by attribute:")
    print(f"{'':<64}" + "".join(f"{t[:11]:>12}" for t in tags))
    for name, row in by_tag.items():
        print(f"{name[:63]:<64}" + "".join(f"{row[t]:>12.3f}" for t in tags))


def paired_against_first(clip_aucs: dict[str, np.ndarray]) -> dict[str, dict[str, float]]:
    """Each generator's per-clip AUC minus the first generator's, with a bootstrap 95 % interval.

    Args:
        clip_aucs: ``{generator label: [clips] success AUC, mean over the training seeds}``.

    Returns:
        ``{label: paired_bootstrap(...)}`` for every label but the first
        generator's; empty when the first generator was not run.
    """
    first = next(iter(GENERATORS))
    if first not in clip_aucs:
        return {}
    return {label: paired_bootstrap(aucs, clip_aucs[first]) for label, aucs in clip_aucs.items() if label != first}


def print_paired(paired: dict[str, dict[str, float]]) -> None:
    """One line per generator: its per-clip AUC minus the first generator's, interval and wins."""
    for label, p in paired.items():
        print(f"per clip, {label} - first generator AUC: {p['mean']:+.3f} (95 % {p['low']:+.3f} .. "
              f"{p['high']:+.3f}), higher on {p['wins']} of {p['num_sequences']} clips")


def seed_runs(label: str, names) -> list[str]:
    """The tracker names among ``names`` that are training seeds of generator ``label`` (``"<label> seed <k>"``)."""
    return [name for name in names if name.startswith(f"{label} seed ")]


def seed_mean_clip_aucs(by_clip: dict[str, dict[str, float]]) -> dict[str, np.ndarray]:
    """``{label: [clips] AUC averaged over the training seeds}`` from ``{tracker: {clip: AUC}}``."""
    clip_aucs = {}
    for label in GENERATORS:
        runs = seed_runs(label, by_clip)
        if runs:
            clips = list(by_clip[runs[0]])
            clip_aucs[label] = np.mean([[by_clip[n][c] for c in clips] for n in runs], axis=0)
    return clip_aucs


def pool(paths: list[Path]) -> None:
    """Print the paired test over the clips of several runs' ``results.json`` (e.g. two benchmark seeds).

    Raises:
        SystemExit: when a file has no per-clip AUCs (written by runs before they were stored).
    """
    runs = [json.loads(path.read_text()) for path in paths]
    for path, run in zip(paths, runs):
        if "auc_by_clip" not in run:
            raise SystemExit(f"{path} has no per-clip AUCs (auc_by_clip); evaluate its bundles again "
                             f"with this script's --reuse to write them")
    for bench_name in runs[0]["auc_by_clip"]:
        pooled: dict[str, list[np.ndarray]] = {}
        for run in runs:
            for label, aucs in seed_mean_clip_aucs(run["auc_by_clip"].get(bench_name, {})).items():
                pooled.setdefault(label, []).append(aucs)
        print(f"{bench_name}, pooled over {len(paths)} runs:")
        for label in [label for label, parts in pooled.items() if len(parts) < len(runs)]:
            print(f"  {label}: left out, evaluated in only {len(pooled.pop(label))} of the {len(runs)} runs")
        pooled = {label: np.concatenate(parts) for label, parts in pooled.items()}
        for label, aucs in pooled.items():
            print(f"  {label}: mean AUC {aucs.mean():.3f} over {aucs.size} clips")
        print_paired(paired_against_first(pooled))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--steps", type=int, default=400, help="training steps per generator (the demo's 400)")
    parser.add_argument("--width", type=float, default=0.5, help="AlexNet width multiplier")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0],
                        help="training seeds; each generator trains once per seed, AUCs are also averaged")
    parser.add_argument("--bench-seed", type=int, default=1, help="benchmark seed (1: never used while tuning)")
    parser.add_argument("--num-sequences", type=int, default=12)
    parser.add_argument("--length", type=int, default=80)
    parser.add_argument("--only", nargs="+", help="run names to train (default: all of GENERATORS)")
    parser.add_argument("--versions", type=int, nargs="+", default=[1, 2], help="benchmark renderer versions")
    parser.add_argument("--out", type=Path, default=ROOT / "outputs" / "compare_generators")
    parser.add_argument("--override", nargs="+", default=[], metavar="KEY=VALUE",
                        help="Hydra overrides for every row's training, after the row's own (optim=sgd: "
                             "the demo's earlier optimiser); --reuse refuses a bundle trained with other "
                             "overrides, so give each set of overrides its own --out")
    parser.add_argument("--reuse", action="store_true",
                        help="keep bundles an earlier run exported under --out instead of training them again")
    parser.add_argument("--pool", nargs="+", type=Path, metavar="RESULTS_JSON",
                        help="pool the per-clip AUCs of earlier runs' results.json files (e.g. two benchmark "
                             "seeds) into one paired test; trains and evaluates nothing")
    args = parser.parse_args()
    log_to_console()  # siamtrack's messages (training, export), as the apps show them
    if args.pool:
        pool(args.pool)
        return

    from siamtrack.data.sequences import synthetic_benchmark
    from siamtrack.engine.pipeline import train_export_evaluate
    from siamtrack.eval import evaluate_trackers, print_table
    from siamtrack.eval.baselines import TemplateMatchingTracker

    benchmarks = {f"benchmark_v{v}": synthetic_benchmark(seed=args.bench_seed, num_sequences=args.num_sequences,
                                                         length=args.length, version=v) for v in args.versions}
    runs = {f"{label} seed {seed}": train_export_evaluate(
                overrides_for(f"{name}_s{seed}", [*overrides, *args.override], args.steps, args.width, seed),
                args.out, name=f"{name}_s{seed}", benchmarks=benchmarks, reuse=args.reuse)
            for seed in args.seeds for label, (name, overrides) in GENERATORS.items()
            if not args.only or name in args.only}
    table: dict[str, dict[str, float]] = {}
    attribute_table: dict[str, dict[str, dict[str, float]]] = {}
    paired_table: dict[str, dict[str, dict[str, float]]] = {}
    clip_table: dict[str, dict[str, dict[str, float]]] = {}  # per-clip AUCs, so later runs can pool benchmarks
    for bench_name, sequences in benchmarks.items():
        print(f"\nsynthetic benchmark {bench_name} (seed {args.bench_seed})", flush=True)
        results = {name: run.results[bench_name] for name, run in runs.items()}
        results.update(evaluate_trackers({"ncc template matching": TemplateMatchingTracker}, sequences,
                                         progress=False))
        print_table(results)
        aucs = {name: float(r.aggregate.auc) for name, r in results.items()}
        clip_table[bench_name] = {name: {s.name: float(s.auc) for s in r.sequences} for name, r in results.items()}
        by_tag = {name: {tag: float(m.auc) for tag, m in aggregate_by_attribute(r.sequences).items()}
                  for name, r in results.items()}
        for label in GENERATORS:  # mean over the training seeds
            seeded = seed_runs(label, results)
            if seeded:
                mean_name = f"{label}, mean of {len(seeded)} seeds"
                aucs[mean_name] = float(np.mean([aucs[n] for n in seeded]))
                by_tag[mean_name] = {tag: float(np.mean([by_tag[n][tag] for n in seeded]))
                                     for tag in by_tag[seeded[0]]}
        table[bench_name] = aucs
        attribute_table[bench_name] = by_tag
        print_attribute_table(by_tag)
        paired = paired_against_first(seed_mean_clip_aucs(clip_table[bench_name]))
        paired_table[bench_name] = paired
        print_paired(paired)
    print("\nsuccess AUC (one-pass):")
    for bench_name, aucs in table.items():
        print(f"  {bench_name}: " + ", ".join(f"{n} {a:.3f}" for n, a in aucs.items()))
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "results.json").write_text(json.dumps({"steps": args.steps, "width": args.width, "seeds": args.seeds,
                                                       "bench_seed": args.bench_seed, "overrides": args.override,
                                                       "auc": table,
                                                       "auc_by_attribute": attribute_table,
                                                       "paired_vs_first": paired_table,
                                                       "auc_by_clip": clip_table}, indent=2))
    print(f"results in {args.out / 'results.json'}")


if __name__ == "__main__":
    main()
