"""OTB-style (generic) and VOT-style folders: one folder per sequence; OTB attribute files.

Layouts:

* **OTB-style / generic** (``otb``): ``root/<seq>/img/*.jpg`` or frames directly
  in ``root/<seq>/``, with ``groundtruth_rect.txt`` or ``groundtruth.txt``
  (rectangles; commas, tabs or spaces, which OTB mixes) and an optional
  ``attributes.txt`` (the sequence's tags, e.g. ``occlusion, scale_variation``).
* **VOT-style** (``vot``): ``root/<seq>/color/*.jpg`` or ``root/<seq>/*.jpg`` with
  ``groundtruth.txt``; a line is a rectangle (4 numbers) or a polygon (6 or
  more, converted to its axis-aligned box).

Lines of ``nan`` or empty boxes mark frames without a target (NaN rows), which
the overlap metrics exclude and count and the detection metrics use as negatives.
Not handled: OTB-100's per-sequence start/end frames (``David``, ``Tiger1`` ...)
and the two-target ``Jogging`` / ``Skating2`` files; such folders raise a
frame/box count mismatch instead of silently misaligning.

Attributes for a whole benchmark come from one file read by
:func:`load_attributes` (``<name> tag tag`` or ``<name>: tag, tag`` per line,
or a JSON object ``{name: [tags]}``) and applied with :func:`apply_attributes`
(``siamtrack-eval attributes=<file>``).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from siamtrack.data.readers.common import (LoadReport, check_count, parse_boxes, read_text, require_frames,
                                           split_fields)
from siamtrack.data.registry import register_reader
from siamtrack.data.sequence import Sequence

__all__ = ["ATTRIBUTES_FILE", "load_folders", "load_otb", "load_vot", "load_attributes", "apply_attributes"]

#: A sequence folder's own tags (OTB-style layout).
ATTRIBUTES_FILE = "attributes.txt"

_GT_NAMES = {"otb": ("groundtruth_rect.txt", "groundtruth.txt"), "vot": ("groundtruth.txt",)}
_FRAME_DIRS = {"otb": ("img",), "vot": ("color",)}


def load_folders(root: str | Path, layout: str = "otb", report: LoadReport | None = None) -> list[Sequence]:
    """Read an OTB-style (generic) or VOT-style root: one folder per sequence.

    Args:
        root: Folder of sequence folders.
        layout: ``otb`` (``img/`` or frames in place; ``groundtruth_rect.txt``
            or ``groundtruth.txt``; rectangles) or ``vot`` (``color/`` or frames
            in place; ``groundtruth.txt``; rectangles or polygons).
        report: Filled with counts when given.

    Returns:
        One :class:`Sequence` per folder with annotations, sorted by name,
        tagged from its ``attributes.txt`` when there is one.

    Raises:
        FileNotFoundError: if no sequence folder is found, or one has no frames.
        AnnotationError: on malformed files or a frame/box count mismatch.
    """
    if layout not in _GT_NAMES:
        raise ValueError(f"layout must be 'otb' or 'vot', got {layout!r}")
    root = Path(root)
    if not root.is_dir():
        raise FileNotFoundError(f"dataset root not found: {root}")
    report = report if report is not None else LoadReport()
    sequences = []
    for folder in sorted(p for p in root.iterdir() if p.is_dir()):
        gt_path = next((folder / n for n in _GT_NAMES[layout] if (folder / n).is_file()), None)
        if gt_path is None:
            report.notes.append(f"{folder.name}: no {' or '.join(_GT_NAMES[layout])}, skipped")
            continue
        frame_dir = next((folder / d for d in _FRAME_DIRS[layout] if (folder / d).is_dir()), folder)
        frames = require_frames(frame_dir)
        boxes = parse_boxes(gt_path, allow_polygon=layout == "vot")
        check_count(gt_path, boxes, frames, frame_dir)
        report.sequences += 1
        report.frames += len(frames)
        report.absent += int(np.isnan(boxes[:, 0]).sum())
        tags = folder / ATTRIBUTES_FILE
        attributes = tuple(split_fields(read_text(tags))) if tags.is_file() else ()
        sequences.append(Sequence(name=folder.name, boxes=boxes, attributes=attributes,
                                  frame_paths=[str(p) for p in frames]))
    if not sequences:
        raise FileNotFoundError(f"{root}: no sequence folder with {' or '.join(_GT_NAMES[layout])} found "
                                f"({layout} layout expected)")
    return sequences


@register_reader("otb", root_help="folder of <seq>/img/*.jpg + groundtruth_rect.txt (or frames in place)")
def load_otb(root: str | Path, report: LoadReport | None = None) -> list[Sequence]:
    """OTB-style / generic folders of sequences (:func:`load_folders` with ``layout="otb"``)."""
    return load_folders(root, "otb", report)


@register_reader("vot", root_help="folder of <seq>/color/*.jpg + groundtruth.txt (rectangles or polygons)")
def load_vot(root: str | Path, report: LoadReport | None = None) -> list[Sequence]:
    """VOT-style folders of sequences, polygons as axis-aligned boxes (:func:`load_folders` with ``layout="vot"``)."""
    return load_folders(root, "vot", report)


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
    text = read_text(path)
    if text.lstrip().startswith("{"):
        try:
            data = json.loads(text)
        except json.JSONDecodeError as err:
            raise ValueError(f"{path}: not valid JSON: {err}") from None
        return {str(k): tuple(str(t) for t in (v if isinstance(v, list) else split_fields(str(v))))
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
        out[name.strip()] = tuple(split_fields(rest))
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
