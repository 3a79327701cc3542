"""torchvision, imported where it is first needed, with one clear error when it cannot load.

Only the SiamRPN family (anchor assignment, proposals, NMS) and TensorBoard's box drawings
use torchvision, so a run of any other family never imports it. A torchvision built for
another torch fails inside its own import: the package index's torchvision for x86_64 is a
CUDA build whose compiled operators need CUDA torch libraries, so beside a CPU torch its
import stops with ``RuntimeError: operator torchvision::nms does not exist``.
:func:`load_torchvision` turns that (and a missing torchvision) into
:class:`TorchvisionUnavailable`, which names both versions and the fix.
"""

from __future__ import annotations

import importlib.metadata
from types import ModuleType

__all__ = ["TorchvisionUnavailable", "load_torchvision"]

#: The fix, in every message: torch and torchvision are built for each other and come from one index.
PAIR_ADVICE = ("install torch and torchvision together from one index (for CPU: both from PyTorch's CPU wheel "
               "index; see siamtrack's docs/install.md)")


class TorchvisionUnavailable(ImportError):
    """torchvision is not installed, or cannot load beside the installed torch."""


def _version(dist: str) -> str:
    try:
        return importlib.metadata.version(dist)
    except importlib.metadata.PackageNotFoundError:
        return "(not installed)"


def load_torchvision(needed_by: str = "this") -> ModuleType:
    """``torchvision`` with its ``ops`` and ``utils`` imported.

    Args:
        needed_by: What needs it, for the message (``"the siamrpn family"``).

    Returns:
        The ``torchvision`` package.

    Raises:
        TorchvisionUnavailable: naming the torch and torchvision versions and how to install a matching pair.
    """
    try:
        import torchvision
        import torchvision.ops
        import torchvision.utils
    except (ImportError, RuntimeError) as exc:  # RuntimeError: its compiled operators did not register
        raise TorchvisionUnavailable(
            f"{needed_by} needs torchvision, which cannot load beside torch {_version('torch')} (torchvision "
            f"{_version('torchvision')}: {exc}); {PAIR_ADVICE}", name="torchvision") from exc
    return torchvision
