"""ILSVRC VID: ``Annotations/VID/<split>/**/<frame>.xml`` and ``Data/VID/<split>/**/<frame>.JPEG``.

Several tracks (``trackid``) per video: one :class:`Sequence` each, NaN where
that track is not annotated. The XML is read with the stdlib ``expat`` parser.
"""

from __future__ import annotations

import xml.parsers.expat
from collections import defaultdict
from pathlib import Path

import numpy as np

from siamtrack.data.readers.common import AnnotationError, LoadReport
from siamtrack.data.registry import register_reader
from siamtrack.data.sequence import Sequence
from siamtrack.image_files import natural_key

__all__ = ["load_vid"]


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


@register_reader("vid", root_help="ILSVRC VID folder holding Annotations/VID/ and Data/VID/", splits=("train", "val"),
                 eval_split="val")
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
        xmls = sorted(by_video[video], key=lambda x: natural_key(x.name))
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
