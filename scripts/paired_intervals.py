"""Paired per-sequence differences with bootstrap 95 % intervals, from ``siamtrack-eval`` outputs.

Reads one or more ``sequences.csv`` files that ``siamtrack-eval`` wrote for the
same benchmark (e.g. a run with the baselines and a run with a bundle under
other tracker settings), and prints each tracker's one-pass AUC and fps, then
``reference - tracker`` for every other tracker: the mean per-sequence AUC
difference with the percentile-bootstrap 95 % interval of
:func:`siamtrack.eval.metrics.paired_bootstrap` (the sequence is the unit).

Usage::

    python scripts/paired_intervals.py outputs/eval/A/sequences.csv outputs/eval/B/sequences.csv \\
        --reference siamfc_mobilenetv2 [--metric auc]
"""

from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path

import numpy as np

from siamtrack.eval.metrics import paired_bootstrap


def read_runs(paths: list[Path], metric: str) -> dict[str, dict[str, tuple[float, float]]]:
    """Tracker -> sequence -> ``(metric, fps)`` over every file (a tracker named twice is an error)."""
    runs: dict[str, dict[str, tuple[float, float]]] = {}
    for path in paths:
        seen: dict[str, dict[str, tuple[float, float]]] = {}
        with open(path, newline="") as f:
            for row in csv.DictReader(f):
                seen.setdefault(row["tracker"], {})[row["sequence"]] = (float(row[metric]), float(row["fps"]))
        clash = sorted(set(seen) & set(runs))
        if clash:
            raise SystemExit(f"{path}: tracker(s) {clash} also in an earlier file; give each run its own name=")
        runs.update(seen)
    return runs


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("files", nargs="+", type=Path, help="sequences.csv files of siamtrack-eval")
    parser.add_argument("--reference", required=True, help="the tracker the others are compared with")
    parser.add_argument("--metric", default="auc", help="a per-sequence column of sequences.csv (default auc)")
    args = parser.parse_args(argv)
    runs = read_runs(args.files, args.metric)
    if args.reference not in runs:
        raise SystemExit(f"no tracker {args.reference!r}; found {sorted(runs)}")
    names = sorted(runs[args.reference])
    for tracker, seqs in runs.items():
        if sorted(seqs) != names:
            raise SystemExit(f"{tracker} ran on other sequences than {args.reference}: the files are not one benchmark")
    print(f"{len(names)} sequences; {args.metric} (mean over sequences), fps (mean over sequences)")
    for tracker, seqs in runs.items():
        values = np.array([seqs[n][0] for n in names])
        fps = np.array([seqs[n][1] for n in names])
        print(f"  {tracker:24s} {args.metric} {values.mean():.3f}   fps {fps.mean():6.1f}")
    ref = np.array([runs[args.reference][n][0] for n in names])
    print(f"paired per-sequence differences, bootstrap 95 % intervals ({args.reference} - other):")
    for tracker, seqs in runs.items():
        if tracker == args.reference:
            continue
        p = paired_bootstrap(ref, np.array([seqs[n][0] for n in names]))
        print(f"  {args.reference} - {tracker}: {p['mean']:+.3f} [{p['low']:+.3f}, {p['high']:+.3f}] "
              f"(higher on {p['wins']} of {p['num_sequences']})")


if __name__ == "__main__":
    sys.exit(main())
