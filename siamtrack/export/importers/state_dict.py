"""Reading a peer's ``.pth`` as plain tensors and renaming its keys onto a siamtrack network.

Peers save their weights as a bare ``state_dict`` (siamfc-pytorch's
``torch.save(net.state_dict(), ...)``), or wrapped in a training snapshot
``{"epoch", "state_dict", "optimizer"}`` (pysot), sometimes with the
``module.`` prefix of ``nn.DataParallel``. Everything is read with
``torch.load(weights_only=True)``: a file that carries pickled code or objects
is refused, never executed.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Sequence

import torch
from torch import nn

from siamtrack.models.pretrained import PretrainedError
from siamtrack.models.pretrained import read_state_dict as _read_weights

__all__ = ["WeightImportError", "check_renamed", "finite_positive", "load_renamed", "read_state_dict", "rename_table",
           "require_tensor"]

#: Shown at most this many names per problem, so a wrong architecture gives a readable message.
_SHOW = 6


class WeightImportError(ValueError):
    """A peer's checkpoint or config cannot be imported; the message names the file and key."""


def read_state_dict(path: str | Path) -> dict[str, torch.Tensor]:
    """Load a peer's weights as ``{name: tensor}`` without running any pickled code.

    :func:`siamtrack.models.pretrained.read_state_dict` (the one reader of
    weight files), its errors as :class:`WeightImportError`.

    Args:
        path: A ``.pth`` holding a state dict, or a dict with a ``"state_dict"``
            entry (pysot's training snapshots); ``module.`` prefixes are dropped.

    Returns:
        Tensors on the CPU, by key.

    Raises:
        WeightImportError: naming the file, when it is missing, unreadable, holds
            pickled objects (e.g. a whole ``nn.Module`` saved with ``torch.save(net)``),
            is not a mapping of names to tensors (the offending key is named), or
            holds a tensor claiming more values than the file stores (a stride-0 or
            expanded view: its widths would size a network far beyond the file).
    """
    try:
        return _read_weights(path, what="checkpoint")
    except PretrainedError as exc:
        raise WeightImportError(str(exc)) from exc.__cause__


def require_tensor(state: dict[str, torch.Tensor], key: str, where: str, ndim: int) -> torch.Tensor:
    """``state[key]`` with ``ndim`` dimensions, or an error naming the key (for reading widths)."""
    if key not in state:
        raise WeightImportError(f"{where}: missing key {key!r}")
    if state[key].ndim != ndim:
        raise WeightImportError(f"{where}: key {key!r} has shape {list(state[key].shape)}, "
                                f"expected a {ndim}-D tensor")
    return state[key]


def _names(keys: Sequence[str]) -> str:
    shown = ", ".join(repr(k) for k in keys[:_SHOW])
    return shown + (f" and {len(keys) - _SHOW} more" if len(keys) > _SHOW else "")


def rename_table(model: nn.Module, modules: Sequence[tuple[str, str]]) -> dict[str, str]:
    """Peer key → siamtrack key for every tensor of ``model``.

    Args:
        model: The siamtrack network to fill.
        modules: ``(siamtrack module path, peer module path)`` pairs, e.g.
            ``("backbone.conv5", "backbone.conv5.0")``; a tensor ``<ours>.<leaf>``
            is read from ``<theirs>.<leaf>``, a tensor named ``<ours>`` itself from ``<theirs>``.

    Raises:
        RuntimeError: if the table leaves a tensor of ``model`` uncovered or covers
            one twice (a bug in the importer, not in the user's file).
    """
    table: dict[str, str] = {}
    covered: dict[str, int] = {name: 0 for name in model.state_dict()}
    for ours, theirs in modules:
        for name in covered:
            if name == ours or name.startswith(ours + "."):  # a module's tensors, or one tensor by its name
                table[theirs + name[len(ours):]] = name
                covered[name] += 1
    wrong = [name for name, count in covered.items() if count != 1]
    if wrong:
        raise RuntimeError(f"importer key table covers these tensors 0 or several times: {wrong[:_SHOW]}")
    return table


def check_renamed(model: nn.Module, state: dict[str, torch.Tensor], modules: Sequence[tuple[str, str]],
                  where: str, architecture: str) -> dict[str, str]:
    """Check that a peer's keys and shapes are exactly ``model``'s under the renaming; copy nothing.

    ``model`` may live on the ``meta`` device (only its tensors' names and
    shapes are read), so a peer's file is checked against the network it
    describes before that network is allocated.

    Returns:
        The rename table (:func:`rename_table`).

    Raises:
        WeightImportError: naming the missing, unexpected or mis-shaped keys (in the peer's own names).
    """
    table = rename_table(model, modules)
    target = model.state_dict()
    missing = [k for k in table if k not in state and not k.endswith("num_batches_tracked")]
    unexpected = sorted(k for k in state if k not in table)
    problems = []
    if missing:
        problems.append(f"missing key(s) {_names(missing)}")
    if unexpected:
        problems.append(f"unexpected key(s) {_names(unexpected)}")
    for key, ours in table.items():
        if key in state and state[key].shape != target[ours].shape:
            problems.append(f"key {key!r} has shape {list(state[key].shape)}, expected {list(target[ours].shape)}")
    if problems:
        raise WeightImportError(f"checkpoint {where} does not match {architecture}: " + "; ".join(problems))
    return table


def load_renamed(model: nn.Module, state: dict[str, torch.Tensor], modules: Sequence[tuple[str, str]],
                 where: str, architecture: str) -> None:
    """Copy a peer's tensors into ``model`` under siamtrack's names, checking every key and shape.

    ``num_batches_tracked`` counters may be absent (older PyTorch wrote none;
    they play no part at inference). Everything else must match exactly: the
    peer's network has no tensor siamtrack would leave at its initial value,
    and siamtrack drops nothing the peer computes with.

    Args:
        model: The siamtrack network (changed in place).
        state: The peer's state dict (:func:`read_state_dict`).
        modules: Module correspondence, see :func:`rename_table`.
        where: What to name in errors (the checkpoint path).
        architecture: The peer architecture expected, for the messages.

    Raises:
        WeightImportError: naming the missing, unexpected, mis-shaped (:func:`check_renamed`) or
            non-finite keys (in the peer's own names).
    """
    table = check_renamed(model, state, modules, where, architecture)
    target = model.state_dict()
    mapped = {}
    for key, ours in table.items():
        if key not in state:  # an absent num_batches_tracked: keep the fresh counter
            mapped[ours] = target[ours]
            continue
        value = state[key].detach().to(target[ours].dtype)
        if value.is_floating_point() and not bool(torch.isfinite(value).all()):
            raise WeightImportError(f"checkpoint {where}: key {key!r} holds non-finite values")
        mapped[ours] = value
    model.load_state_dict(mapped, strict=True)


def finite_positive(value, name: str, where: str) -> float:
    """``float(value)`` if it is a finite number > 0, else an error naming ``name`` in ``where``."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
        raise WeightImportError(f"{where}: {name} must be a positive number, got {value!r}")
    return float(value)
