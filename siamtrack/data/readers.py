"""Readers for the tracking datasets people already have on disk (numpy + cv2 + stdlib, no torch).

Every reader returns :class:`~siamtrack.data.sequence.Sequence` objects (one
per target *track*) whose frames stay on disk; a row of NaN in ``boxes`` marks
a frame where the target is absent, unannotated or has a zero-size box.

Layouts:

* **GOT-10k** (:func:`load_got10k`): ``root/{train,val}/<seq>/00000001.jpg ...`` with
  ``groundtruth.txt`` (``x,y,w,h`` per line), ``absence.label`` (1 = absent) and
  ``cover.label`` (visible fraction 0-8); an optional ``list.txt`` orders the split.
* **OTB-style / generic** (:func:`load_folders` with ``layout="otb"``):
  ``root/<seq>/img/*.jpg`` or frames directly in ``root/<seq>/``, with
  ``groundtruth_rect.txt`` or ``groundtruth.txt``; comma, tab or space separated.
* **VOT-style** (``layout="vot"``): ``root/<seq>/color/*.jpg`` or ``root/<seq>/*.jpg``
  with ``groundtruth.txt``; a line is a rectangle (4 numbers) or a polygon
  (6 or more, converted to its axis-aligned box).
* **ILSVRC VID** (:func:`load_vid`): ``Annotations/VID/<split>/**/<frame>.xml`` and
  ``Data/VID/<split>/**/<frame>.JPEG``; several tracks (``trackid``) per video.

Coordinates are taken as written (0-based continuous for GOT-10k and VID; OTB
and VOT files are 1-based, a one-pixel offset that training ignores).

Errors: a malformed annotation (wrong number of fields, non-numeric values,
negative size, fewer or more boxes than frames) raises :class:`AnnotationError`
naming the file and the 1-based line; a missing frame file names its path.
"""

from __future__ import annotations

import re
import xml.parsers.expat
from collections import defaultdict
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from siamtrack.data.sequence import Sequence

__all__ = ["AnnotationError", "IMAGE_SUFFIXES", "LoadReport", "parse_boxes", "read_label_file", "load_got10k",
           "load_folders", "load_vid", "load_dataset", "LAYOUTS"]

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".bmp")
LAYOUTS = ("got10k", "otb", "vot", "vid")
_SEPARATORS = re.compile(r"[,\s]+")


class AnnotationError(ValueError):
    """A malformed annotation file; the message names the file and the line."""


@dataclass
class LoadReport:
    """What a reader skipped or blanked out, printed by the pair sampler at start-up.

    Attributes:
        sequences: Tracks read.
        frames: Frames over all tracks.
        absent: Frames marked absent (absence label, NaN line or zero-size box).
        low_cover: GOT-10k frames blanked because ``cover`` was below the threshold.
        notes: Free-form remarks (e.g. folders without annotations).
    """

    sequences: int = 0
    frames: int = 0
    absent: int = 0
    low_cover: int = 0
    notes: list[str] = field(default_factory=list)

    def merge(self, other: "LoadReport") -> None:
        self.sequences += other.sequences
        self.frames += other.frames
        self.absent += other.absent
        self.low_cover += other.low_cover
        self.notes += other.notes


def _natural_key(path: Path) -> list:
    # "img10" after "img9", in case frames are not zero-padded.
    return [int(tok) if tok.isdigit() else tok.lower() for tok in re.split(r"(\d+)", path.name)]


def list_frames(folder: Path) -> list[Path]:
    """Image files in ``folder``, in natural order."""
    return sorted((p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES and p.is_file()),
                  key=_natural_key)


def parse_boxes(path: str | Path, allow_polygon: bool = False) -> np.ndarray:
    """Parse a box-per-line annotation file.

    Args:
        path: Text file; fields separated by commas, tabs or spaces; blank lines skipped.
        allow_polygon: Accept polygons (an even number ≥ 6 of ``x, y`` values,
            VOT) and convert them to their axis-aligned bounding box.

    Returns:
        ``[T, 4]`` float64 ``(x, y, w, h)``; all-NaN rows where the file says
        ``nan`` or the box has zero width or height (target absent).

    Raises:
        AnnotationError: naming the file and 1-based line of a malformed
            entry (field count, non-numeric value, negative size).
        FileNotFoundError: if the file is missing.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"annotation file not found: {path}")
    rows = []
    for lineno, line in enumerate(path.read_text().splitlines(), start=1):
        text = line.strip()
        if not text:
            continue
        fields_ = [f for f in _SEPARATORS.split(text) if f]
        n = len(fields_)
        if n != 4 and not (allow_polygon and n >= 6 and n % 2 == 0):
            want = "4 numbers x,y,w,h" + (" or a polygon of >= 3 points" if allow_polygon else "")
            raise AnnotationError(f"{path}: line {lineno}: expected {want}, got {n} field(s): {line!r}")
        try:
            values = np.array([float(f) for f in fields_], np.float64)
        except ValueError:
            raise AnnotationError(f"{path}: line {lineno}: non-numeric value in {line!r}") from None
        if np.isnan(values).all():
            rows.append([np.nan] * 4)
            continue
        if not np.isfinite(values).all():
            raise AnnotationError(f"{path}: line {lineno}: non-finite value in {line!r}")
        if n == 4:
            box = values
        else:
            xs, ys = values[0::2], values[1::2]
            box = np.array([xs.min(), ys.min(), xs.max() - xs.min(), ys.max() - ys.min()])
        if box[2] < 0 or box[3] < 0:
            raise AnnotationError(f"{path}: line {lineno}: negative box size w={box[2]:g}, h={box[3]:g}")
        rows.append(box if box[2] > 0 and box[3] > 0 else [np.nan] * 4)
    return np.asarray(rows, np.float64).reshape(-1, 4)


def read_label_file(path: str | Path, count: int, lo: int, hi: int) -> np.ndarray:
    """Read a one-integer-per-line label file (GOT-10k ``absence.label``, ``cover.label``).

    Args:
        path: The file.
        count: Expected number of lines (frames).
        lo: Smallest valid value.
        hi: Largest valid value.

    Returns:
        ``[count]`` int64.

    Raises:
        AnnotationError: naming file and line on a bad value or a wrong line count.
    """
    path = Path(path)
    values = []
    for lineno, line in enumerate(path.read_text().splitlines(), start=1):
        text = line.strip()
        if not text:
            continue
        try:
            v = int(float(text))
        except ValueError:
            raise AnnotationError(f"{path}: line {lineno}: expected an integer, got {line!r}") from None
        if not lo <= v <= hi:
            raise AnnotationError(f"{path}: line {lineno}: value {v} outside [{lo}, {hi}]")
        values.append(v)
    if len(values) != count:
        raise AnnotationError(f"{path}: {len(values)} labels for {count} frames")
    return np.asarray(values, np.int64)


def _check_count(gt_path: Path, boxes: np.ndarray, frames: list, frame_dir: Path) -> None:
    if len(boxes) < len(frames):
        raise AnnotationError(f"{gt_path}: fewer boxes ({len(boxes)}) than frames ({len(frames)}) in {frame_dir}")
    if len(boxes) > len(frames):
        raise AnnotationError(f"{gt_path}: more boxes ({len(boxes)}) than frames ({len(frames)}) in {frame_dir}; "
                              "a frame file is missing?")


def load_got10k(root: str | Path, split: str = "train", min_cover: int = 1,
                report: LoadReport | None = None) -> list[Sequence]:
    """Read a GOT-10k split.

    Args:
        root: Folder holding ``train/`` and/or ``val/`` (or the split folder itself).
        split: ``train`` or ``val`` (``test`` has no per-frame boxes).
        min_cover: Frames whose ``cover.label`` is below this (0-8 scale) are
            treated as absent; 0 keeps every frame not marked absent.
        report: Filled with counts when given.

    Returns:
        One :class:`Sequence` per folder, sorted by name (or ``list.txt`` order).

    Raises:
        FileNotFoundError: if the split folder or its sequences are missing.
        AnnotationError: on malformed files.
    """
    root = Path(root)
    base = root / split if (root / split).is_dir() else root
    if not base.is_dir():
        raise FileNotFoundError(f"GOT-10k split folder not found: {root / split}")
    list_file = base / "list.txt"
    if list_file.is_file():
        names = [n.strip() for n in list_file.read_text().splitlines() if n.strip()]
        folders = [base / n for n in names]
    else:
        folders = sorted(p.parent for p in base.glob("*/groundtruth.txt"))
    if not folders:
        raise FileNotFoundError(f"{base}: no <seq>/groundtruth.txt found (GOT-10k layout expected)")
    report = report if report is not None else LoadReport()
    sequences = []
    for folder in folders:
        gt_path = folder / "groundtruth.txt"
        if not folder.is_dir():
            raise FileNotFoundError(f"{list_file}: sequence folder {folder} is missing")
        boxes = parse_boxes(gt_path)
        frames = list_frames(folder)
        _check_count(gt_path, boxes, frames, folder)
        absent = np.isnan(boxes[:, 0])
        if (folder / "absence.label").is_file():
            absent |= read_label_file(folder / "absence.label", len(frames), 0, 1).astype(bool)
        low = np.zeros(len(frames), bool)
        if (folder / "cover.label").is_file() and min_cover > 0:
            low = (read_label_file(folder / "cover.label", len(frames), 0, 8) < min_cover) & ~absent
        boxes[absent | low] = np.nan
        report.sequences += 1
        report.frames += len(frames)
        report.absent += int(absent.sum())
        report.low_cover += int(low.sum())
        sequences.append(Sequence(name=folder.name, boxes=boxes, frame_paths=[str(p) for p in frames]))
    return sequences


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
        One :class:`Sequence` per folder with annotations, sorted by name.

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
        frames = list_frames(frame_dir)
        if not frames:
            raise FileNotFoundError(f"{frame_dir}: no {'/'.join(IMAGE_SUFFIXES)} frames")
        boxes = parse_boxes(gt_path, allow_polygon=layout == "vot")
        _check_count(gt_path, boxes, frames, frame_dir)
        report.sequences += 1
        report.frames += len(frames)
        report.absent += int(np.isnan(boxes[:, 0]).sum())
        sequences.append(Sequence(name=folder.name, boxes=boxes, frame_paths=[str(p) for p in frames]))
    if not sequences:
        raise FileNotFoundError(f"{root}: no sequence folder with {' or '.join(_GT_NAMES[layout])} found "
                                f"({layout} layout expected)")
    return sequences


def _parse_vid_xml(path: Path) -> list[tuple[int, np.ndarray]]:
    """``(trackid, box)`` pairs of one ILSVRC VID annotation file.

    Raises:
        AnnotationError: naming the file and line of malformed XML or a bad field.
    """
    objects: list[dict] = []
    stack: list[str] = []
    text: list[str] = []
    parser = xml.parsers.expat.ParserCreate()

    def start(name: str, _attrs) -> None:
        stack.append(name)
        text.clear()
        if name == "object":
            objects.append({"line": parser.CurrentLineNumber})

    def end(name: str) -> None:
        stack.pop()
        if objects and "object" in stack and name in ("trackid", "xmin", "xmax", "ymin", "ymax"):
            objects[-1][name] = ("".join(text).strip(), parser.CurrentLineNumber)
        text.clear()

    parser.StartElementHandler = start
    parser.EndElementHandler = end
    parser.CharacterDataHandler = text.append
    try:
        parser.Parse(path.read_bytes(), True)
    except xml.parsers.expat.ExpatError as err:
        raise AnnotationError(f"{path}: line {err.lineno}: malformed XML ({xml.parsers.expat.errors.messages[err.code]})"
                              ) from None
    out = []
    for obj in objects:
        values = {}
        for key in ("trackid", "xmin", "xmax", "ymin", "ymax"):
            if key not in obj:
                raise AnnotationError(f"{path}: line {obj['line']}: <object> without <{key}>")
            raw, line = obj[key]
            try:
                values[key] = float(raw)
            except ValueError:
                raise AnnotationError(f"{path}: line {line}: <{key}> is not a number: {raw!r}") from None
        w, h = values["xmax"] - values["xmin"], values["ymax"] - values["ymin"]
        if w < 0 or h < 0:
            raise AnnotationError(f"{path}: line {obj['line']}: negative box size w={w:g}, h={h:g}")
        out.append((int(values["trackid"]), np.array([values["xmin"], values["ymin"], w, h], np.float64)))
    return out


def load_vid(root: str | Path, split: str = "train", report: LoadReport | None = None) -> list[Sequence]:
    """Read ILSVRC VID: one :class:`Sequence` per (video, trackid).

    Args:
        root: Folder holding ``Annotations/VID/`` and ``Data/VID/``.
        split: ``train`` or ``val``.
        report: Filled with counts when given.

    Returns:
        Tracks named ``<video>/<trackid>``; each spans the whole video with NaN
        rows where that track is not annotated.

    Raises:
        FileNotFoundError: if the annotation folder is missing or a frame file
            of an annotation is missing (naming the path).
        AnnotationError: on malformed XML.
    """
    root = Path(root)
    ann_root = root / "Annotations" / "VID" / split
    data_root = root / "Data" / "VID" / split
    if not ann_root.is_dir():
        raise FileNotFoundError(f"ILSVRC VID annotations not found: {ann_root}")
    by_video: dict[Path, list[Path]] = defaultdict(list)
    for xml_path in ann_root.rglob("*.xml"):
        by_video[xml_path.parent].append(xml_path)
    if not by_video:
        raise FileNotFoundError(f"{ann_root}: no .xml annotation files")
    report = report if report is not None else LoadReport()
    sequences = []
    for video in sorted(by_video):
        xmls = sorted(by_video[video], key=_natural_key)
        rel = video.relative_to(ann_root)
        frame_paths = []
        for x in xmls:
            frame = data_root / rel / (x.stem + ".JPEG")
            if not frame.is_file():
                raise FileNotFoundError(f"{x}: frame file missing: {frame}")
            frame_paths.append(str(frame))
        tracks: dict[int, np.ndarray] = {}
        for t, x in enumerate(xmls):
            for trackid, box in _parse_vid_xml(x):
                if trackid not in tracks:
                    tracks[trackid] = np.full((len(xmls), 4), np.nan)
                tracks[trackid][t] = box if box[2] > 0 and box[3] > 0 else np.nan
        for trackid in sorted(tracks):
            boxes = tracks[trackid]
            report.sequences += 1
            report.frames += len(xmls)
            report.absent += int(np.isnan(boxes[:, 0]).sum())
            sequences.append(Sequence(name=f"{rel.as_posix()}/{trackid}", boxes=boxes, frame_paths=frame_paths))
        if not tracks:
            report.notes.append(f"{rel.as_posix()}: no objects, skipped")
    return sequences


def load_dataset(layout: str, root: str | Path, split: str = "train", min_cover: int = 1,
                 report: LoadReport | None = None) -> list[Sequence]:
    """Dispatch to the reader for ``layout`` (one of :data:`LAYOUTS`)."""
    if not root:
        raise ValueError(f"dataset layout {layout!r} needs a root folder (data.root=<folder>)")
    if layout == "got10k":
        return load_got10k(root, split, min_cover, report)
    if layout in ("otb", "vot"):
        return load_folders(root, layout, report)
    if layout == "vid":
        return load_vid(root, split, report)
    raise ValueError(f"unknown dataset layout {layout!r}; expected one of {LAYOUTS}")


def total_frames(sequences: Iterable[Sequence]) -> int:
    """Frames over all sequences."""
    return sum(len(s) for s in sequences)
