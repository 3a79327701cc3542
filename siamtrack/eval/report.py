"""Tables, plots and JSON for benchmark results (``{tracker name: BenchmarkResult}``)."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Mapping

from siamtrack.eval.runner import BenchmarkResult

__all__ = ["format_table", "print_table", "results_to_dict", "save_json", "save_plots"]

_COLUMNS = (("AUC", "auc", "{:.3f}"), ("P@20", "precision20", "{:.3f}"),
            ("SR@0.5", "success_rate", "{:.3f}"), ("CLE(px)", "cle", "{:.1f}"))


def _ranked(results: Mapping[str, BenchmarkResult]) -> list[tuple[str, BenchmarkResult]]:
    # Best first, as in the OTB plots, so the legend reads as a ranking.
    return sorted(results.items(), key=lambda kv: -kv[1].aggregate.auc)


def format_table(results: Mapping[str, BenchmarkResult]) -> str:
    """A fixed-width table: one row per tracker (best AUC first).

    Columns: success AUC, precision@20 px, success rate (IoU > 0.5), mean centre
    location error, mean FPS.
    """
    name_width = max(7, *(len(n) for n in results))
    header = f"{'tracker':<{name_width}}" + "".join(f"{c:>10}" for c, _, _ in _COLUMNS) + f"{'FPS':>10}"
    lines = [header, "-" * len(header)]
    for name, res in _ranked(results):
        cells = "".join(f"{fmt.format(getattr(res.aggregate, attr)):>10}" for _, attr, fmt in _COLUMNS)
        lines.append(f"{name:<{name_width}}{cells}{res.fps:>10.1f}")
    first = next(iter(results.values())).aggregate
    lines.append(f"({first.num_sequences} sequences, {first.num_frames} frames, "
                 f"{first.num_excluded} without ground truth excluded)")
    return "\n".join(lines)


def print_table(results: Mapping[str, BenchmarkResult], file=None) -> None:
    """Print :func:`format_table` to ``file`` (default stdout)."""
    print(format_table(results), file=file)


def _json_safe(value):
    """NaN / inf → ``None`` so the file is strict JSON."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_json_safe(v) for v in value]
    return value


def results_to_dict(results: Mapping[str, BenchmarkResult]) -> dict:
    """Every figure as plain Python: per tracker, aggregate + per-sequence metrics, curves, FPS."""
    out = {}
    for name, res in results.items():
        out[name] = {
            "fps": res.fps,
            "aggregate": res.aggregate.to_dict(),
            "sequences": [dict(m.to_dict(), fps=run.fps, seconds=run.seconds)
                          for m, run in zip(res.sequences, res.runs)],
        }
    return out


def save_json(results: Mapping[str, BenchmarkResult], path: str | Path, extra: dict | None = None) -> Path:
    """Write :func:`results_to_dict` (plus ``extra``, e.g. the config) as strict JSON.

    Non-finite numbers (frame-0 scores, IoU of excluded frames) become ``null``.

    Returns:
        The path written.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    payload = {"trackers": results_to_dict(results), **(extra or {})}
    path.write_text(json.dumps(_json_safe(payload), indent=1, allow_nan=False))
    return path


def _plot(curves: list[tuple[str, object, object]], title: str, xlabel: str, ylabel: str, path: Path) -> None:
    # The object-oriented API renders with Agg and leaves pyplot's global state alone.
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6, 4.5), dpi=100)
    ax = fig.add_subplot()
    for label, x, y in curves:
        ax.plot(x, y, label=label, linewidth=1.8)
    ax.set(title=title, xlabel=xlabel, ylabel=ylabel, ylim=(0, 1.02), xlim=(x[0], x[-1]))
    ax.grid(alpha=0.3)
    ax.legend(loc="lower left" if "Success" in title else "lower right", fontsize=8)
    fig.tight_layout()
    fig.savefig(path)


def save_plots(results: Mapping[str, BenchmarkResult], out_dir: str | Path) -> list[Path]:
    """Write ``success.png`` and ``precision.png``, one curve per tracker.

    Returns:
        The two paths written.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    ranked = [(n, r.aggregate) for n, r in _ranked(results)]
    success = [(f"{n} [AUC {a.auc:.3f}]", a.success_thresholds, a.success) for n, a in ranked]
    precision = [(f"{n} [P@20 {a.precision20:.3f}]", a.precision_thresholds, a.precision)
                 for n, a in sorted(ranked, key=lambda na: -na[1].precision20)]
    paths = [out_dir / "success.png", out_dir / "precision.png"]
    _plot(success, "Success plot (one pass)", "IoU threshold", "success rate", paths[0])
    _plot(precision, "Precision plot (one pass)", "centre error threshold (px)", "precision", paths[1])
    return paths
