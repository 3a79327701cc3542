"""Build a network described by an untrusted file only once its size is known to fit what the file stores.

A checkpoint's stored config, or a peer's weights and config, say how wide the
network is; the tensors that fill it come from the same file. Building the
network first and checking the tensors afterwards lets a few kilobytes ask for
gigabytes (``model.net.backbone.width: 64`` beside the tensors of a narrow net,
a conv weight of claimed shape ``[10**6, ...]``). :func:`build_checked`
builds it once on PyTorch's ``meta`` device, which gives every parameter and
buffer its shape without allocating anything, compares those with the tensors
the file holds (names and shapes, and the number of values the file really
stores), and only then builds it for real. It is generic: any network the
registry or an importer can build is measured the same way.
"""

from __future__ import annotations

from typing import Callable, Iterable, Mapping

import torch
from torch import nn

from siamtrack.stored_tensors import stored_elements

__all__ = ["build_checked", "file_values"]

#: Shown at most this many names per kind of mismatch.
_SHOW = 3


def file_values(tensors: Iterable[torch.Tensor]) -> int:
    """How many values the given tensors' storages hold together, each storage counted once.

    Storages loaded with ``torch.load`` were read from the file, so this is
    bounded by the file's size whatever shapes the tensors claim.
    """
    seen: dict[int, int] = {}
    for tensor in tensors:
        storage = tensor.untyped_storage()
        seen[storage.data_ptr() or id(storage)] = stored_elements(tensor)
    return sum(seen.values())


def _listed(names: list[str]) -> str:
    shown = ", ".join(names[:_SHOW])
    return shown + (f" and {len(names) - _SHOW} more" if len(names) > _SHOW else "")


def _mismatches(shapes: Mapping[str, tuple[int, ...]], expected: Mapping[str, torch.Tensor]) -> list[str]:
    """What differs between the network's tensors (``shapes``) and the file's (``expected``), in words."""
    missing = sorted(k for k in shapes if k not in expected)
    unexpected = sorted(k for k in expected if k not in shapes)
    reshaped = [f"{k} is {list(expected[k].shape)} in the file, {list(shapes[k])} in the network"
                for k in shapes if k in expected and tuple(expected[k].shape) != shapes[k]]
    problems = []
    if reshaped:
        problems.append(_listed(reshaped))
    if missing:
        problems.append(f"missing from the file: {_listed(missing)}")
    if unexpected:
        problems.append(f"not in the network: {_listed(unexpected)}")
    return problems


def build_checked(build: Callable[[], nn.Module], where: str, values: int,
                  expected: Mapping[str, torch.Tensor] | None = None,
                  error: type[Exception] = ValueError,
                  check: Callable[[nn.Module], object] | None = None) -> nn.Module:
    """``build()``, after a ``meta``-device dry run showed that the network fits the file.

    Args:
        build: Makes the network (random weights); called twice, first under
            ``torch.device("meta")``, so it must allocate nothing itself
            outside PyTorch's factory functions.
        where: The file, named in errors (e.g. ``"checkpoint runs/a/step_4.pt"``).
        values: How many values the file stores for the network (:func:`file_values`).
        expected: The tensors that will be loaded into it, by ``state_dict`` name; when
            given, their names and shapes must be the network's exactly.
        error: The exception type raised (the caller's own error class).
        check: A further check of the ``meta`` network before the size is compared, e.g.
            an importer's key-by-key comparison under its renaming; it raises the caller's
            own error, so a file of the wrong architecture is named key by key.

    Returns:
        The network, built for real (CPU).

    Raises:
        error: if the tensor names or shapes differ from ``expected`` (a few are
            named), or the network holds more values than ``values``; nothing
            of the network's size was allocated then.
    """
    with torch.device("meta"):
        probe = build()
    if check is not None:
        check(probe)
    state = probe.state_dict()
    if expected is not None:
        problems = _mismatches({k: tuple(v.shape) for k, v in state.items()}, expected)
        if problems:
            raise error(f"{where}: its weights do not fit the network its config describes ("
                        + "; ".join(problems) + "); the config or the weights were changed after training")
    needed = sum(v.numel() for v in state.values())
    if needed > values:
        raise error(f"{where}: the network it describes holds {needed:,} values, but the file stores only "
                    f"{values:,}; refusing to build it (the described sizes do not match the stored weights)")
    del probe, state
    return build()
