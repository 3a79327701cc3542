"""LaSOT: ``root/<class>/<seq>/img/00000001.jpg ...`` with ``groundtruth.txt`` and two flag files.

``groundtruth.txt`` holds ``x,y,w,h`` per line (1-based, a one-pixel offset
that training ignores); ``full_occlusion.txt`` and ``out_of_view.txt`` one line
of comma-separated 0/1 flags, one per frame: flagged frames are absent.
``root/training_set.txt`` / ``testing_set.txt`` (one sequence name per line),
when present, select ``split=train`` / ``test``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from siamtrack.data.readers.common import (LoadReport, check_count, parse_boxes, read_flag_file, read_text,
                                           require_frames)
from siamtrack.data.registry import register_reader
from siamtrack.data.sequence import Sequence
from siamtrack.image_files import natural_key

__all__ = ["LASOT_SPLIT_FILES", "LASOT_FLAG_FILES", "load_lasot"]

LASOT_SPLIT_FILES = {"train": "training_set.txt", "test": "testing_set.txt"}
LASOT_FLAG_FILES = ("full_occlusion.txt", "out_of_view.txt")


def _lasot_names(root: Path, split: str, found: dict[str, Path], report: LoadReport) -> list[str]:
    """Sequence names of ``split``: its split file, else the complement of the other one, else all."""
    own = root / LASOT_SPLIT_FILES[split]
    other = root / LASOT_SPLIT_FILES["test" if split == "train" else "train"]
    if own.is_file():
        listed = list(dict.fromkeys(n.strip() for n in read_text(own).splitlines() if n.strip()))
        names = [n for n in listed if n in found]
        if not names:
            raise FileNotFoundError(f"{own}: none of its {len(listed)} sequences is under {root}/<class>/<seq>/")
        if len(names) < len(listed):
            missing = [n for n in listed if n not in found]
            report.notes.append(f"{own.name}: {len(missing)} of {len(listed)} sequences not on disk (e.g. "
                                f"{', '.join(missing[:3])}), skipped")
        return names
    if other.is_file():
        excluded = {n.strip() for n in read_text(other).splitlines() if n.strip()}
        names = [n for n in found if n not in excluded]
        report.notes.append(f"no {own.name}: split={split} uses the {len(names)} sequences not in {other.name}")
        if not names:
            raise FileNotFoundError(f"{root}: every sequence on disk is in {other.name}; none left for split={split}")
        return names
    report.notes.append(f"no {own.name} or {other.name} in {root}: using all {len(found)} sequences "
                        f"(split={split} has no effect)")
    return list(found)


@register_reader("lasot", root_help="LaSOT folder of <class>/<seq>/img/*.jpg + groundtruth.txt",
                 splits=("train", "test"), eval_split="test")
def load_lasot(root: str | Path, split: str = "train", report: LoadReport | None = None) -> list[Sequence]:
    """Read LaSOT (or a folder in its layout, e.g. LaSOT extension).

    Frames flagged in ``full_occlusion.txt`` or ``out_of_view.txt`` get NaN
    boxes, so they are never sampled. A sequence without those files keeps all
    its boxes (counted in a note).

    Split: with ``root/training_set.txt`` (``split=train``) or
    ``root/testing_set.txt`` (``split=test``) the listed sequences found on disk
    are read (the others are counted in a note: LaSOT is often downloaded a few
    classes at a time); with only the other split's file, the sequences not in
    it; with neither, every sequence.

    Args:
        root: Folder of class folders ``<class>/<seq>/``.
        split: ``train`` or ``test``.
        report: Filled with counts when given.

    Returns:
        One :class:`Sequence` per sequence folder, named by the folder
        (``airplane-1``), in class then natural order (or split-file order).

    Raises:
        FileNotFoundError: if the root, its sequences or a sequence's frames are missing.
        AnnotationError: on malformed files or a frame/box/flag count mismatch.
        ValueError: on a split other than ``train`` or ``test``.
    """
    if split not in LASOT_SPLIT_FILES:
        raise ValueError(f"LaSOT split must be one of {sorted(LASOT_SPLIT_FILES)}, got {split!r}")
    root = Path(root)
    if not root.is_dir():
        raise FileNotFoundError(f"dataset root not found: {root}")
    found: dict[str, Path] = {}
    ground_truths = root.glob("*/*/groundtruth.txt")
    for gt in sorted(ground_truths, key=lambda p: (p.parent.parent.name, natural_key(p.parent.name))):
        name = gt.parent.name
        if name in found:
            raise FileNotFoundError(f"{root}: sequence name {name!r} appears twice ({found[name]} and {gt.parent}); "
                                    "LaSOT names must be unique")
        found[name] = gt.parent
    if not found:
        raise FileNotFoundError(f"{root}: no <class>/<seq>/groundtruth.txt found (LaSOT layout expected)")
    report = report if report is not None else LoadReport()
    no_flags = 0
    sequences = []
    for name in _lasot_names(root, split, found, report):
        folder = found[name]
        frame_dir = folder / "img" if (folder / "img").is_dir() else folder
        frames = require_frames(frame_dir)
        gt_path = folder / "groundtruth.txt"
        boxes = parse_boxes(gt_path)
        check_count(gt_path, boxes, frames, frame_dir)
        hidden = np.zeros(len(frames), bool)
        flag_files = [folder / f for f in LASOT_FLAG_FILES if (folder / f).is_file()]
        no_flags += len(flag_files) < len(LASOT_FLAG_FILES)
        for flag_file in flag_files:
            hidden |= read_flag_file(flag_file, len(frames))
        boxes[hidden] = np.nan
        report.sequences += 1
        report.frames += len(frames)
        report.absent += int(np.isnan(boxes[:, 0]).sum())
        report.hidden += int(hidden.sum())
        sequences.append(Sequence(name=name, boxes=boxes, frame_paths=[str(p) for p in frames]))
    if no_flags:
        report.notes.append(f"{no_flags} sequence(s) without {' or '.join(LASOT_FLAG_FILES)}: "
                            "their frames count as visible")
    return sequences
