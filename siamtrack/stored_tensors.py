"""What a loaded tensor really holds: tensors that claim more values than their storage has (torch only).

A tensor saved as a stride-0 or overlapping view (``torch.zeros(1).expand(10**6, 10**6)``) is a few bytes
in the file but reads as a huge one: any operation over it (a finiteness check, a copy into a network)
would allocate its full size. Every reader of an untrusted weights file (checkpoints, peers' weights,
pretrained backbones) refuses them before it touches a value.
"""

from __future__ import annotations

from typing import Any

import torch

__all__ = ["expanded_tensors", "stored_elements"]


def stored_elements(tensor: torch.Tensor) -> int:
    """How many elements of ``tensor``'s dtype its storage really holds (what a file gave it)."""
    return tensor.untyped_storage().nbytes() // max(tensor.element_size(), 1)


def expanded_tensors(payload: Any, prefix: str = "") -> list[str]:
    """Dotted names of the tensors in ``payload`` that claim more elements than their storage holds.

    A tensor saved as a stride-0 or overlapping view (``torch.zeros(1).expand(10**6, 10**6)``) is a few
    bytes in the file but reads as a huge one: any operation over it (a finiteness check, a copy into a
    network) would allocate its full size. Checkpoints and peers' weight files are refused for them.

    Args:
        payload: Nested dicts / lists / tuples of tensors and plain values.
        prefix: Name of ``payload`` itself.

    Returns:
        e.g. ``["modules.model.backbone.conv1.weight"]``; empty when every tensor is backed by its own data.
    """
    if isinstance(payload, torch.Tensor):
        return [] if payload.numel() <= stored_elements(payload) else [prefix or "<tensor>"]
    if isinstance(payload, dict):
        items = payload.items()
    elif isinstance(payload, (list, tuple)):
        items = enumerate(payload)
    else:
        return []
    bad: list[str] = []
    for key, value in items:
        bad += expanded_tensors(value, f"{prefix}.{key}" if prefix else str(key))
    return bad
