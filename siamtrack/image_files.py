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


def natural_key(text: str) -> list[tuple]:
    """Sort key that orders digit runs by value and letters case-insensitively.

    ``img2`` sorts before ``img10`` (datasets do not always zero-pad) and
    ``B.jpg`` between ``a.jpg`` and ``c.jpg``; names equal under that order
    (``img01`` and ``img1``, ``A`` and ``a``) are ordered by their exact text,
    so a listing never depends on the order the file system returns.

    Args:
        text: A file name, or a relative path (its separators sort as text).

    Returns:
        A list of ``(0, value, digits)`` and ``(1, lower-case text, text)`` tuples.
    """
    return [(0, int(part), part) if part.isdigit() else (1, part.lower(), part) for part in _DIGITS.split(text)]


def list_image_files(folder: str | Path) -> list[Path]:
    """Image files directly inside ``folder``, in natural order of their names.

    Raises:
        FileNotFoundError: if ``folder`` is not a folder (naming it).
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise FileNotFoundError(f"frame folder {folder} does not exist")
    return sorted((p for p in folder.iterdir() if is_image_file(p) and p.is_file()), key=lambda p: natural_key(p.name))
