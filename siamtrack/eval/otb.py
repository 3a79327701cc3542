"""Reader for OTB-layout benchmark folders.

Layout::

    root/<name>/img/0001.jpg, 0002.jpg, ...
    root/<name>/groundtruth_rect.txt      one "x,y,w,h" per frame
    root/<name>/attributes.txt            optional: the sequence's tags, e.g. "occlusion, scale_variation"

Separators may be commas, tabs or spaces (OTB mixes them). Lines of ``nan``
(or empty boxes, ``w`` or ``h`` <= 0) mark frames without a target, which the
overlap metrics exclude and count and the detection metrics use as negatives.

Attributes for real data come from a per-sequence ``attributes.txt`` or from
one benchmark-wide file read by :func:`load_attributes` (``<name> tag tag``
or ``<name>: tag, tag`` per line, or a JSON object ``{name: [tags]}``) and
applied with :func:`apply_attributes`.

Not handled: OTB-100's per-sequence start/end frames (``David``, ``Tiger1``
...) and the two-target ``Jogging`` / ``Skating2`` files; such folders raise a
frame/box count mismatch instead of silently misaligning.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np

from siamtrack.data.sequence import Sequence

__all__ = ["GROUNDTRUTH_FILE", "ATTRIBUTES_FILE", "IMAGE_SUFFIXES", "read_groundtruth", "load_otb_sequence",
           "load_otb", "load_attributes", "apply_attributes"]

GROUNDTRUTH_FILE = "groundtruth_rect.txt"
ATTRIBUTES_FILE = "attributes.txt"
IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png")
_SEPARATORS = re.compile(r"[,\s]+")


def read_groundtruth(path: str | Path) -> np.ndarray:
    """Parse an OTB ground-truth file.

    Args:
        path: Text file with one ``x, y, w, h`` per line; blank lines are skipped.

    Returns:
        ``[T, 4]`` float64 boxes.

    Raises:
        ValueError: naming the file and 1-based line number of a malformed line.
    """
    path = Path(path)
    rows = []
    for lineno, line in enumerate(path.read_text().splitlines(), start=1):
        text = line.strip()
        if not text:
            continue
        fields = _SEPARATORS.split(text)
        try:
            if len(fields) != 4:
                raise ValueError(f"{len(fields)} fields")
            rows.append([float(f) for f in fields])
        except ValueError as err:
            raise ValueError(f"{path}: line {lineno}: expected 4 numbers x,y,w,h, got {line!r} ({err})") from None
    return np.asarray(rows, dtype=np.float64).reshape(-1, 4)


def _natural_key(path: Path) -> list:
    # "img10" after "img9", in case frames are not zero-padded.
    return [int(tok) if tok.isdigit() else tok for tok in re.split(r"(\d+)", path.name)]


def load_otb_sequence(folder: str | Path) -> Sequence:
    """Load one OTB sequence folder (frames stay on disk and are read lazily).

    Args:
        folder: ``root/<name>`` with ``img/`` and ``groundtruth_rect.txt``.

    Returns:
        A :class:`Sequence` named after the folder, with ``frame_paths`` set.

    Raises:
        FileNotFoundError: if ``img/`` or its images are missing.
        ValueError: on a malformed ground-truth line or a frame/box count mismatch.
    """
    folder = Path(folder)
    gt_path = folder / GROUNDTRUTH_FILE
    boxes = read_groundtruth(gt_path)
    frames = sorted((p for p in (folder / "img").glob("*") if p.suffix.lower() in IMAGE_SUFFIXES),
                    key=_natural_key)
    if not frames:
        raise FileNotFoundError(f"{folder / 'img'}: no {'/'.join(IMAGE_SUFFIXES)} frames")
    if len(frames) != len(boxes):
        raise ValueError(f"{gt_path}: {len(boxes)} boxes for {len(frames)} frames in {folder / 'img'}")
    attr_path = folder / ATTRIBUTES_FILE
    attributes = tuple(_split_tags(attr_path.read_text())) if attr_path.is_file() else ()
    return Sequence(name=folder.name, boxes=boxes, attributes=attributes, frame_paths=[str(p) for p in frames])


def _split_tags(text: str) -> list[str]:
    return [t for t in _SEPARATORS.split(text.strip()) if t]


def load_attributes(path: str | Path) -> dict[str, tuple[str, ...]]:
    """Read a benchmark-wide attributes file.

    Args:
        path: JSON object ``{name: [tag, ...]}``, or text with one sequence per
            line: ``name tag tag`` or ``name: tag, tag`` (``#`` starts a comment).

    Returns:
        Sequence name → tags.

    Raises:
        ValueError: naming the file for malformed JSON.
    """
    path = Path(path)
    text = path.read_text()
    if text.lstrip().startswith("{"):
        try:
            data = json.loads(text)
        except json.JSONDecodeError as err:
            raise ValueError(f"{path}: not valid JSON: {err}") from None
        return {str(k): tuple(str(t) for t in (v if isinstance(v, list) else _split_tags(str(v))))
                for k, v in data.items()}
    out = {}
    for line in text.splitlines():
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        if ":" in line:
            name, rest = line.split(":", 1)
        else:  # the first whitespace-separated token is the name
            name, *tail = line.split(None, 1)
            rest = tail[0] if tail else ""
        out[name.strip()] = tuple(_split_tags(rest))
    return out


def apply_attributes(sequences: list[Sequence], attributes: dict[str, tuple[str, ...]]) -> list[str]:
    """Set each sequence's tags from ``attributes`` (sequences not listed keep theirs).

    Returns:
        Names in ``attributes`` that match no sequence (likely typos; the caller may warn).
    """
    by_name = {s.name: s for s in sequences}
    for name, tags in attributes.items():
        if name in by_name:
            by_name[name].attributes = tuple(tags)
    return sorted(set(attributes) - set(by_name))


def load_otb(root: str | Path) -> list[Sequence]:
    """Load every sequence under an OTB-layout root, sorted by name.

    Args:
        root: Folder whose sub-folders each hold ``img/`` and ``groundtruth_rect.txt``.

    Returns:
        The sequences.

    Raises:
        FileNotFoundError: if ``root`` holds no sequence folder.
    """
    root = Path(root)
    folders = sorted(p.parent for p in root.glob(f"*/{GROUNDTRUTH_FILE}"))
    if not folders:
        raise FileNotFoundError(f"{root}: no <name>/{GROUNDTRUTH_FILE} found (OTB layout expected)")
    return [load_otb_sequence(f) for f in folders]
