"""Summaries of Hydra multirun training sweeps."""

from __future__ import annotations

import csv
import json
from pathlib import Path
from typing import Any

from hydra.experimental.callback import Callback
from omegaconf import DictConfig

FINAL_METRICS = "final_metrics.json"


def write_final_metrics(run_dir: str | Path, overrides: list[str], result: dict[str, Any]) -> Path:
    """Record one run's final validation metrics next to its checkpoints."""
    path = Path(run_dir) / FINAL_METRICS
    path.write_text(json.dumps({"overrides": overrides, "step": result["step"], "final": result["final"],
                                "checkpoint": result["checkpoint"]}, indent=2) + "\n")
    return path


def summarize_train_sweep(sweep_dir: str | Path, sort_key: str = "peak_error_px") -> list[dict[str, Any]]:
    """Collect every job's ``final_metrics.json`` under ``sweep_dir`` into ``summary.csv``.

    Returns:
        Rows (overrides + metrics), best first by ``sort_key`` (lower is better).
    """
    sweep_dir = Path(sweep_dir)
    rows = []
    for path in sorted(sweep_dir.glob(f"*/{FINAL_METRICS}")):
        data = json.loads(path.read_text())
        rows.append({"job": path.parent.name, "overrides": " ".join(data["overrides"]), **data["final"]})
    rows.sort(key=lambda r: r.get(sort_key, float("inf")))
    if rows:
        keys = list(dict.fromkeys(k for r in rows for k in r))
        with open(sweep_dir / "summary.csv", "w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=keys)
            writer.writeheader()
            writer.writerows(rows)
    return rows


class SweepSummary(Callback):
    """Hydra callback: after a multirun, print and save the final metrics of every job."""

    def on_multirun_end(self, config: DictConfig, **kwargs: Any) -> None:
        rows = summarize_train_sweep(config.hydra.sweep.dir)
        if not rows:
            return
        print(f"\nsweep summary ({len(rows)} runs, best first; {Path(config.hydra.sweep.dir) / 'summary.csv'}):")
        for r in rows:
            metrics = "  ".join(f"{k} {v:.4g}" for k, v in r.items() if isinstance(v, float))
            print(f"  [{r['job']}] {r['overrides']}: {metrics}")
