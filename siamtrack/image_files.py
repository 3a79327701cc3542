"""Image files on disk: the suffixes siamtrack reads and the order it reads them in (stdlib only).

One suffix list and one natural sort for every place that lists frames or
photos: the dataset readers (:mod:`siamtrack.data.readers`), the photo
library (:mod:`siamtrack.data.photos`) and the runtime's frame folders
(:mod:`siamtrack.runtime.video`), so a folder gives the same frames in the
same order to training, evaluation and tracking. Stdlib only, so the runtime
may import it (it imports nothing from :mod:`siamtrack.data`).
"""

from __future__ import annotations

import re
from pathlib import Path

__all__ = ["IMAGE_SUFFIXES", "is_image_file", "natural_key", "list_image_files"]

#: Image suffixes (lower case; matched in any letter case) that cv2 decodes and siamtrack lists as frames or photos.
IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff", ".webp", ".ppm", ".pgm")

_DIGITS = re.compile(r"(\d+)")


def is_image_file(path: str | Path) -> bool:
    """Whether ``path``'s suffix is one of :data:`IMAGE_SUFFIXES` (any letter case)."""
    return Path(path).suffix.lower() in IMAGE_SUFFIXES


def natural_key(text: str) -> tuple[tuple, str]:
    """Sort key that orders digit runs by value and letters case-insensitively.

    ``img2`` sorts before ``img10`` (datasets do not always zero-pad) and
    ``B.jpg`` between ``a.jpg`` and ``c.jpg``; names equal under that order
    (``img01`` and ``img1``, ``A`` and ``a``) are ordered by their exact text,
    so a listing never depends on the order the file system returns.

    Args:
        text: A file name, or a relative path (its separators sort as text).

    Returns:
        ``(parts, text)``: ``parts`` alternate lower-case text and the values of the digit runs
        (``re.split`` puts text at even and digits at odd positions, so any two keys compare).
    """
    parts = tuple(int(part) if i % 2 else part.lower() for i, part in enumerate(_DIGITS.split(text)))
    return parts, text


def list_image_files(folder: str | Path) -> list[Path]:
    """Image files directly inside ``folder``, in natural order of their names.

    Raises:
        FileNotFoundError: if ``folder`` is not a folder (naming it).
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise FileNotFoundError(f"frame folder {folder} does not exist")
    return sorted((p for p in folder.iterdir() if is_image_file(p) and p.is_file()), key=lambda p: natural_key(p.name))
