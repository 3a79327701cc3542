"""Atomic, plain-data checkpoints loaded with ``torch.load(weights_only=True)``."""

from __future__ import annotations

import os
import re
import tempfile
from pathlib import Path
from typing import Any

import torch

CHECKPOINT_FORMAT = 1
_STEP_FILE = re.compile(r"step_(\d+)\.pt$")


class CheckpointError(RuntimeError):
    """A checkpoint is missing, truncated, corrupt or not a siamtrack checkpoint."""


def save_checkpoint(path: str | Path, payload: dict[str, Any]) -> Path:
    """Write ``payload`` to ``path`` atomically.

    The data goes to a temporary file in the same folder, is flushed to disk
    and then renamed over ``path``, so a crash never leaves a half-written
    checkpoint under the final name.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name, suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            torch.save({"format_version": CHECKPOINT_FORMAT, **payload}, f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def load_checkpoint(path: str | Path, map_location: str | torch.device = "cpu") -> dict[str, Any]:
    """Load a checkpoint written by :func:`save_checkpoint`.

    Raises:
        CheckpointError: naming the file, when it is missing, unreadable,
            carries pickled code, or lacks the siamtrack checkpoint keys.
    """
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"checkpoint {path} does not exist; pass trainer.resume=auto or an existing .pt file")
    try:
        data = torch.load(path, map_location=map_location, weights_only=True)
    except Exception as exc:  # torch raises several types for truncated/corrupt/unsafe files
        raise CheckpointError(f"checkpoint {path} cannot be loaded ({type(exc).__name__}: {str(exc)[:200]}); "
                              "it is truncated, corrupt or not a plain-data checkpoint") from exc
    if not isinstance(data, dict) or "modules" not in data or "config" not in data:
        raise CheckpointError(f"checkpoint {path} is not a siamtrack checkpoint (missing 'modules'/'config')")
    if data.get("format_version", 0) > CHECKPOINT_FORMAT:
        raise CheckpointError(f"checkpoint {path} has format {data['format_version']}, newer than this "
                              f"siamtrack ({CHECKPOINT_FORMAT}); upgrade siamtrack")
    return data


def checkpoint_path(ckpt_dir: str | Path, step: int) -> Path:
    """``<ckpt_dir>/step_<step>.pt`` with a zero-padded step."""
    return Path(ckpt_dir) / f"step_{step:08d}.pt"


def find_latest(ckpt_dir: str | Path) -> Path | None:
    """The newest loadable checkpoint in ``ckpt_dir``, skipping broken ones."""
    ckpt_dir = Path(ckpt_dir)
    if not ckpt_dir.is_dir():
        return None
    candidates = sorted((p for p in ckpt_dir.iterdir() if _STEP_FILE.search(p.name)),
                        key=lambda p: int(_STEP_FILE.search(p.name).group(1)), reverse=True)
    for p in candidates:
        try:
            load_checkpoint(p)
        except CheckpointError as exc:
            print(f"warning: skipping {exc}")
            continue
        return p
    return None
