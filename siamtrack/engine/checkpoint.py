"""Atomic, plain-data checkpoints loaded with ``torch.load(weights_only=True)``."""

from __future__ import annotations

import logging
import os
import re
import tempfile
from pathlib import Path
from typing import Any, Sequence

import torch

from siamtrack.stored_tensors import expanded_tensors

CHECKPOINT_FORMAT = 1
log = logging.getLogger(__name__)
_STEP_FILE = re.compile(r"step_(\d+)\.pt$")


class CheckpointError(RuntimeError):
    """A checkpoint is missing, truncated, corrupt, non-finite or not a siamtrack checkpoint."""


def nonfinite_tensors(payload: Any, prefix: str = "") -> list[str]:
    """Dotted names of the floating-point tensors in ``payload`` that hold NaN or inf.

    Args:
        payload: Nested dicts / lists / tuples of tensors and plain values
            (a checkpoint payload: module and optimiser state dicts, ...).
        prefix: Name of ``payload`` itself.

    Returns:
        e.g. ``["modules.model.backbone.bn1.running_mean"]``; empty when all are finite.
    """
    if isinstance(payload, torch.Tensor):
        finite = not payload.is_floating_point() or bool(torch.isfinite(payload).all())
        return [] if finite else [prefix or "<tensor>"]
    if isinstance(payload, dict):
        items = payload.items()
    elif isinstance(payload, (list, tuple)):
        items = enumerate(payload)
    else:
        return []
    bad: list[str] = []
    for key, value in items:
        bad += nonfinite_tensors(value, f"{prefix}.{key}" if prefix else str(key))
    return bad


def _describe(names: list[str]) -> str:
    shown = ", ".join(names[:3]) + (f" and {len(names) - 3} more" if len(names) > 3 else "")
    return f"{len(names)} tensor(s) hold NaN/inf ({shown})"


def save_checkpoint(path: str | Path, payload: dict[str, Any]) -> Path:
    """Write ``payload`` to ``path`` atomically.

    The data goes to a temporary file in the same folder, is flushed to disk
    and then renamed over ``path``, so a crash never leaves a half-written
    checkpoint under the final name.

    Raises:
        CheckpointError: (nothing written) when a floating-point tensor of
            ``payload`` (weights, buffers such as BatchNorm statistics,
            optimiser state) holds NaN or inf, naming it.
    """
    path = Path(path)
    bad = nonfinite_tensors(payload)
    if bad:
        raise CheckpointError(
            f"refusing to write checkpoint {path}: {_describe(bad)}, so the run's state is poisoned. The "
            f"checkpoints already in {path.parent} are untouched: resume from the newest with "
            "trainer.resume=auto and a lower optim.lr or a trainer.grad_clip, or check the data")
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
            carries pickled code, lacks the siamtrack checkpoint keys, holds a
            tensor larger than its stored data (a stride-0 view,
            :func:`~siamtrack.stored_tensors.expanded_tensors`),
            or its weights or optimiser state hold NaN/inf (naming the tensor).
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
    # Before anything reads the tensors' values: a stride-0 view would make that read allocate its claimed size.
    expanded = expanded_tensors(data)
    if expanded:
        raise CheckpointError(f"checkpoint {path} holds {len(expanded)} tensor(s) that claim more values than the "
                              f"file stores (stride-0 or overlapping views, e.g. {expanded[0]}); siamtrack-train "
                              "never writes those: the file is not a plain checkpoint")
    bad = nonfinite_tensors({k: data[k] for k in ("modules", "optimizers") if k in data})
    if bad:
        raise CheckpointError(f"checkpoint {path} is poisoned: {_describe(bad)}; use an earlier checkpoint of "
                              "that run (trainer.resume=auto skips this one)")
    return data


def checkpoint_path(ckpt_dir: str | Path, step: int) -> Path:
    """``<ckpt_dir>/step_<step>.pt`` with a zero-padded step."""
    return Path(ckpt_dir) / f"step_{step:08d}.pt"


def step_files(ckpt_dir: str | Path) -> list[Path]:
    """The ``step_*.pt`` files of ``ckpt_dir``, newest step first (loadable or not; none if it is missing)."""
    ckpt_dir = Path(ckpt_dir)
    if not ckpt_dir.is_dir():
        return []
    return sorted((p for p in ckpt_dir.iterdir() if _STEP_FILE.search(p.name)),
                  key=lambda p: int(_STEP_FILE.search(p.name).group(1)), reverse=True)


def check_new_run(run_dir: str | Path, resume: Any) -> None:
    """Refuse to start a run from step 0 in a folder that already holds another run's checkpoints.

    A second run without ``trainer.resume`` would overwrite the first one's
    ``step_*.pt`` up to its own last step and leave the later ones, so the
    folder (and a later ``resume=auto``) would mix two runs.

    Args:
        run_dir: The run folder (its ``checkpoints/`` is looked at).
        resume: The run's ``trainer.resume`` (anything set means it continues a run).

    Raises:
        CheckpointError: naming the folder, its newest checkpoint and the two ways on.
    """
    if resume:
        return
    found = step_files(Path(run_dir) / "checkpoints")
    if found:
        raise CheckpointError(
            f"run folder {run_dir} already holds the checkpoints of a run ({len(found)} file(s), newest "
            f"{found[0].name}); continue that run with trainer.resume=auto, or start a new one under another "
            "run_name=... (or hydra.run.dir=...); nothing in the folder was changed")


def find_latest(ckpt_dir: str | Path) -> Path | None:
    """The newest loadable checkpoint in ``ckpt_dir``, skipping broken ones."""
    for p in step_files(ckpt_dir):
        try:
            load_checkpoint(p)
        except CheckpointError as exc:
            log.warning(f"skipping {exc}")
            continue
        return p
    return None


def init_from_checkpoint(module: torch.nn.Module, path: str | Path, prefixes: Sequence[str],
                         module_name: str = "model") -> list[str]:
    """Copy the weights under ``prefixes`` from another run's checkpoint into ``module``.

    Transfer, not resume: only parameters and buffers whose names start with
    one of ``prefixes`` (e.g. ``backbone.``) are copied, so a SiamRPN can start
    from a trained SiamFC's backbone; optimiser, schedule and step are not touched.

    Args:
        module: The network to initialise (its ``state_dict`` names).
        path: A siamtrack checkpoint (:func:`save_checkpoint`).
        prefixes: Name prefixes to copy; each must match at least one tensor.
        module_name: Which entry of the checkpoint's ``modules`` to read.

    Returns:
        The copied tensor names.

    Raises:
        CheckpointError: if the file is bad, lacks ``module_name``, a prefix
            matches nothing in ``module``, or a tensor under a prefix is
            missing from the checkpoint or has another shape.
    """
    data = load_checkpoint(path)
    source = data["modules"].get(module_name)
    if source is None:
        raise CheckpointError(f"checkpoint {path} has no module {module_name!r} (it holds {sorted(data['modules'])})")
    target = module.state_dict()
    copied = []
    for prefix in prefixes:
        names = [n for n in target if n.startswith(prefix)]
        if not names:
            raise CheckpointError(f"init prefix {prefix!r} matches no tensor of {type(module).__name__}")
        for name in names:
            if name not in source:
                raise CheckpointError(f"checkpoint {path} ({data.get('family', '?')}) lacks {name!r}: its network "
                                      "does not match this one under that prefix (same backbone and width?)")
            if source[name].shape != target[name].shape:
                raise CheckpointError(f"checkpoint {path}: {name!r} has shape {tuple(source[name].shape)}, this "
                                      f"network needs {tuple(target[name].shape)} (same backbone and width?)")
            target[name] = source[name]
            copied.append(name)
    module.load_state_dict(target)
    return copied
