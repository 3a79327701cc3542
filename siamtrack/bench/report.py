"""Tables and JSON files for the bench commands."""

from __future__ import annotations

import json
import platform
from pathlib import Path
from typing import Any, Sequence

__all__ = ["format_table", "machine_info", "write_json"]


def machine_info() -> dict[str, Any]:
    """What the figures were measured on: CPU model, cores, library versions."""
    import os

    import numpy as np

    info: dict[str, Any] = {"platform": platform.platform(), "python": platform.python_version(),
                            "cpu_count": os.cpu_count(), "numpy": np.__version__}
    try:
        with open("/proc/cpuinfo") as f:
            names = [line.split(":", 1)[1].strip() for line in f if line.startswith("model name")]
        info["cpu"] = names[0] if names else platform.processor()
    except OSError:
        info["cpu"] = platform.processor()
    for module in ("torch", "onnxruntime"):
        try:
            info[module] = __import__(module).__version__
        except ImportError:
            pass
    return info


def format_table(rows: Sequence[dict[str, Any]], columns: Sequence[tuple[str, str, str]]) -> str:
    """Render ``rows`` as a fixed-width text table.

    Args:
        rows: One dict per row.
        columns: ``(key, header, format spec)``; a missing key prints blank.
    """
    cells = [[header for _, header, _ in columns]]
    for row in rows:
        cells.append([format(row[key], spec) if row.get(key) is not None else "" for key, _, spec in columns])
    widths = [max(len(r[i]) for r in cells) for i in range(len(columns))]
    lines = ["  ".join(c.rjust(w) for c, w in zip(r, widths)) for r in cells]
    lines.insert(1, "-" * len(lines[0]))
    return "\n".join(lines)


def write_json(path: str | Path | None, record: dict[str, Any]) -> None:
    """Write ``record`` (plus :func:`machine_info`) to ``path`` unless it is empty."""
    if not path:
        return
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"machine": machine_info(), **record}, indent=2) + "\n")
    print(f"wrote {out}")
