"""Summaries of Hydra multirun sweeps of ``siamtrack-eval`` (best tracker hyper-parameters).

Design: every job of ``siamtrack-eval -m tracker.window_influence=0.1,0.3 ...``
writes its own ``results.json`` into its job folder (``<sweep dir>/<job num>/``,
with the job's command-line overrides recorded under ``"overrides"``). After
the last job, Hydra calls :class:`SweepSummaryCallback` (registered in
``configs/eval.yaml`` under ``hydra.callbacks``), which reads every job's
``results.json`` and writes ``sweep_summary.json`` and ``sweep_summary.csv``
into the sweep folder and prints the ranking with the best setting. The
summary only reads files, so it also works after the fact, or for launchers
that run jobs elsewhere::

    python -m siamtrack.eval.sweep outputs/eval_sweep/<date> --metric eao

Ranking: the metric (``sweep.metric`` in the config, default ``auc``) of every
bundle tracker (``info.kind == "bundle"``; baselines do not depend on tracker
hyper-parameters, so they are not ranked) in every job. Lower is better for
``cle``, ``failures`` and ``failures_per_100``; higher for the rest.
"""

from __future__ import annotations

import argparse
import csv
import json
import logging
import math
from pathlib import Path
from typing import Any, Sequence

__all__ = ["METRICS", "LOWER_IS_BETTER", "metric_value", "summarize_sweep", "format_summary",
           "SweepSummaryCallback", "main"]

log = logging.getLogger(__name__)

#: Where each rankable metric lives in a tracker's results.json entry.
METRICS: dict[str, tuple[str, ...]] = {
    "auc": ("aggregate", "auc"),
    "precision20": ("aggregate", "precision20"),
    "norm_precision20": ("aggregate", "norm_precision20"),
    "success_rate": ("aggregate", "success_rate"),
    "mean_iou": ("aggregate", "mean_iou"),
    "cle": ("aggregate", "cle"),
    "eao": ("vot", "aggregate", "eao"),
    "accuracy": ("vot", "aggregate", "accuracy"),
    "failures": ("vot", "aggregate", "failures"),
    "failures_per_100": ("vot", "aggregate", "failures_per_100"),
    "f1": ("detection", "f1"),
    "best_f1": ("detection", "best_f1"),
    "average_precision": ("detection", "average_precision"),
    "fps": ("fps",),
}
LOWER_IS_BETTER = frozenset({"cle", "failures", "failures_per_100"})


def metric_value(entry: dict, metric: str) -> float | None:
    """Read ``metric`` from one tracker's results.json entry (``None`` if absent or null).

    Raises:
        ValueError: for an unknown metric name.
    """
    if metric not in METRICS:
        raise ValueError(f"unknown sweep metric {metric!r}; choose from {sorted(METRICS)}")
    node: Any = entry
    for key in METRICS[metric]:
        if not isinstance(node, dict) or node.get(key) is None:
            return None
        node = node[key]
    return float(node)


def _varying(overrides: list[list[str]]) -> list[list[str]]:
    """Per job, the overrides that are not shared by every job (what the sweep changes)."""
    common = set.intersection(*(set(o) for o in overrides)) if overrides else set()
    return [[o for o in job if o not in common] for job in overrides]


def summarize_sweep(sweep_dir: str | Path, metric: str = "auc", write: bool = True) -> dict:
    """Rank the bundle trackers of every job of a sweep.

    Args:
        sweep_dir: The multirun folder (``hydra.sweep.dir``); job results are
            found as ``<sweep_dir>/**/results.json``.
        metric: A key of :data:`METRICS`.
        write: Also write ``sweep_summary.json`` and ``sweep_summary.csv`` there.

    Returns:
        ``{"metric", "higher_is_better", "rows": [...best first], "best": row | None,
        "skipped": [...]}``; a row is ``{"job", "tracker", "setting", "overrides",
        "value", "tracker_overrides", <every metric>}``.

    Raises:
        FileNotFoundError: if no job wrote a results.json.
    """
    sweep_dir = Path(sweep_dir)
    metric_value({}, metric)  # validate the name before reading anything
    files = sorted(p for p in sweep_dir.glob("**/results.json"))
    if not files:
        raise FileNotFoundError(f"{sweep_dir}: no */results.json from the sweep's jobs")
    jobs, skipped = [], []
    for path in files:
        try:
            payload = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError) as err:  # a job that crashed mid-write must not hide the rest
            skipped.append(f"{path}: {err}")
            continue
        jobs.append((str(path.parent.relative_to(sweep_dir)), payload))
    settings = _varying([list(p.get("overrides") or []) for _, p in jobs])
    rows = []
    for (job, payload), setting in zip(jobs, settings):
        trackers = payload.get("trackers", {})
        bundles = {n: e for n, e in trackers.items() if (e.get("info") or {}).get("kind") == "bundle"}
        for name, entry in (bundles or trackers).items():
            row = {"job": job, "tracker": name, "setting": " ".join(setting) or "(defaults)",
                   "overrides": list(payload.get("overrides") or []),
                   "tracker_overrides": (entry.get("info") or {}).get("tracker_overrides", {}),
                   "value": metric_value(entry, metric)}
            row.update({m: metric_value(entry, m) for m in METRICS})
            rows.append(row)
    higher = metric not in LOWER_IS_BETTER

    def key(row: dict) -> float:
        v = row["value"]
        if v is None or not math.isfinite(v):
            return math.inf  # missing values sort last either way
        return -v if higher else v

    rows.sort(key=key)
    best = rows[0] if rows and rows[0]["value"] is not None and math.isfinite(rows[0]["value"]) else None
    summary = {"sweep_dir": str(sweep_dir), "metric": metric, "higher_is_better": higher, "rows": rows,
               "best": best, "skipped": skipped}
    if write:
        (sweep_dir / "sweep_summary.json").write_text(json.dumps(summary, indent=1))
        with (sweep_dir / "sweep_summary.csv").open("w", newline="") as handle:
            writer = csv.writer(handle)
            cols = ["job", "tracker", "setting", *METRICS]
            writer.writerow(cols)
            for row in rows:
                writer.writerow(["" if row[c] is None else row[c] for c in cols])
    return summary


def format_summary(summary: dict) -> str:
    """Human-readable ranking (best first) and the best setting."""
    metric = summary["metric"]
    rows = summary["rows"]
    width = max([7, *(len(r["setting"]) for r in rows)])
    twidth = max([7, *(len(r["tracker"]) for r in rows)])
    lines = [f"sweep over {summary['sweep_dir']}: {len(rows)} result(s), ranked by {metric} "
             f"({'higher' if summary['higher_is_better'] else 'lower'} is better)",
             f"{'job':>5}  {'tracker':<{twidth}}  {'setting':<{width}}  {metric:>10}"]
    for r in rows:
        value = "-" if r["value"] is None else f"{r['value']:.4f}"
        lines.append(f"{r['job']:>5}  {r['tracker']:<{twidth}}  {r['setting']:<{width}}  {value:>10}")
    best = summary["best"]
    lines.append(f"best: {best['setting']} (job {best['job']}, {best['tracker']}, {metric} {best['value']:.4f})"
                 if best else "best: none (the metric is missing from every job)")
    for s in summary["skipped"]:
        lines.append(f"skipped unreadable {s}")
    return "\n".join(lines)


try:  # Hydra is a hard dependency of the CLI, but keep this module importable without it
    from hydra.experimental.callback import Callback as _HydraCallback
except ImportError:  # pragma: no cover
    _HydraCallback = object


class SweepSummaryCallback(_HydraCallback):
    """Hydra callback: after a multirun, summarise its jobs (see the module docstring).

    Reads the metric from the composed config's ``sweep.metric`` (default
    ``auc``). A failure to summarise is logged as a warning, never raised: the jobs'
    own results are already on disk.
    """

    def on_multirun_end(self, config, **kwargs: Any) -> None:  # noqa: D401 - Hydra hook
        sweep = config.get("sweep") or {}
        metric = sweep.get("metric", "auc") if hasattr(sweep, "get") else "auc"
        try:
            summary = summarize_sweep(config.hydra.sweep.dir, metric=metric)
        except (OSError, ValueError) as err:
            log.warning(f"sweep summary: {err}")
            return
        print(format_summary(summary))
        print(f"wrote {Path(config.hydra.sweep.dir) / 'sweep_summary.json'} and sweep_summary.csv")


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m siamtrack.eval.sweep SWEEP_DIR [--metric M]``: (re)write and print a sweep summary."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("sweep_dir", help="multirun folder holding the jobs' results.json")
    parser.add_argument("--metric", default="auc", choices=sorted(METRICS))
    args = parser.parse_args(argv)
    summary = summarize_sweep(args.sweep_dir, metric=args.metric)
    print(format_summary(summary))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
