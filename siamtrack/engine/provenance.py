"""Provenance: which siamtrack commit and which library versions produced a run or a bundle.

The trainer records :func:`package_versions` in every checkpoint and in
``run_info.json``; export records it again in ``bundle.json``'s ``source``
(``exported_with``), beside the training run's own. Versions are read from the
loaded modules or the installed distributions' metadata, so no library is imported to be named, and
git is asked only about siamtrack's own checkout (:func:`source_commit`).
"""

from __future__ import annotations

import functools
import platform
import subprocess
import sys
from importlib import metadata
from pathlib import Path

import siamtrack

__all__ = ["VERSIONED_MODULES", "package_versions", "source_commit"]

#: The libraries whose versions a run records, by import name (the distribution may be named
#: otherwise: onnxruntime-gpu provides ``onnxruntime``).
VERSIONED_MODULES = ("torch", "numpy", "onnxruntime", "onnx")


@functools.lru_cache(maxsize=1)
def _distributions() -> dict[str, list[str]]:
    return metadata.packages_distributions()


def _version(module: str) -> str:
    """The version of ``module``: its own ``__version__`` when it is already imported (torch's names its build,
    ``2.4.1+cu121``, which the metadata leaves out), else its distribution's; ``"not installed"`` without one."""
    loaded = getattr(sys.modules.get(module), "__version__", None)
    if isinstance(loaded, str):
        return str(loaded)  # a plain str: torch.__version__ is a subclass
    for distribution in _distributions().get(module, ()):
        try:
            return metadata.version(distribution)
        except metadata.PackageNotFoundError:
            continue
    return "not installed"


def package_versions() -> dict[str, str]:
    """``{"siamtrack", "siamtrack_commit", <each of VERSIONED_MODULES>, "python"}`` → version strings.

    Plain ``str`` values: a checkpoint loads with ``weights_only=True``, which refuses str subclasses
    such as ``torch.__version__``.
    """
    return {"siamtrack": siamtrack.__version__, "siamtrack_commit": source_commit(),
            **{module: _version(module) for module in VERSIONED_MODULES}, "python": platform.python_version()}


@functools.lru_cache(maxsize=1)
def source_commit() -> str:
    """The git commit of the siamtrack source that runs, ``+dirty`` when it has uncommitted changes.

    ``"unknown"`` outside a git checkout of siamtrack itself (an installed wheel, even in a venv inside some
    other repository) or without git.
    """
    package = Path(siamtrack.__file__).resolve().parent
    where = str(package)
    try:
        top = subprocess.run(["git", "-C", where, "rev-parse", "--show-toplevel"], capture_output=True, text=True,
                             timeout=10, check=True).stdout.strip()
        if Path(top).resolve() != package.parent:  # e.g. a wheel in a venv that sits inside another repository
            return "unknown"
        sha = subprocess.run(["git", "-C", where, "rev-parse", "HEAD"], capture_output=True, text=True,
                             timeout=10, check=True).stdout.strip()
        dirty = subprocess.run(["git", "-C", where, "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, timeout=10, check=True).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return f"{sha}+dirty" if dirty else sha
