"""GOT-10k: ``root/{train,val}/<seq>/00000001.jpg ...`` with ``groundtruth.txt``, ``absence.label``, ``cover.label``.

``groundtruth.txt`` holds ``x,y,w,h`` per line (0-based continuous),
``absence.label`` 1 where the target is absent, ``cover.label`` its visible
fraction (0-8); an optional ``list.txt`` orders the split.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from siamtrack.data.readers.common import LoadReport, check_count, parse_boxes, read_label_file, read_text
from siamtrack.data.registry import register_reader
from siamtrack.data.sequence import Sequence
from siamtrack.image_files import list_image_files

__all__ = ["load_got10k"]


@register_reader("got10k", root_help="GOT-10k folder holding train/ and val/ (or the split folder)",
                 splits=("train", "val"), eval_split="val", options=("min_cover",), protocols=("got10k",))
def load_got10k(root: str | Path, split: str = "train", min_cover: int = 1,
                report: LoadReport | None = None) -> list[Sequence]:
    """Read a GOT-10k split.

    With ``min_cover=1`` (the default) the frames left are those
    ``ExperimentGOT10k`` counts (cover > 0), except frames marked absent whose
    cover is above 0: the toolkit counts those, this reader does not; a note in
    the report names the sequences where that happens.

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
        names = [n.strip() for n in read_text(list_file).splitlines() if n.strip()]
        folders = [base / n for n in names]
    else:
        folders = sorted(p.parent for p in base.glob("*/groundtruth.txt"))
    if not folders:
        raise FileNotFoundError(f"{base}: no <seq>/groundtruth.txt found (GOT-10k layout expected)")
    report = report if report is not None else LoadReport()
    sequences, visible = [], []
    for folder in folders:
        gt_path = folder / "groundtruth.txt"
        if not folder.is_dir():
            raise FileNotFoundError(f"{list_file}: sequence folder {folder} is missing")
        boxes = parse_boxes(gt_path)
        frames = list_image_files(folder)
        check_count(gt_path, boxes, frames, folder)
        marked = np.zeros(len(frames), bool)
        if (folder / "absence.label").is_file():
            marked = read_label_file(folder / "absence.label", len(frames), 0, 1).astype(bool)
        absent = np.isnan(boxes[:, 0]) | marked
        low = np.zeros(len(frames), bool)
        if (folder / "cover.label").is_file() and min_cover > 0:
            cover = read_label_file(folder / "cover.label", len(frames), 0, 8)
            low = (cover < min_cover) & ~absent
            if np.any(marked & (cover > 0)):
                visible.append(f"{folder.name} ({int(np.count_nonzero(marked & (cover > 0)))})")
        boxes[absent | low] = np.nan
        report.sequences += 1
        report.frames += len(frames)
        report.absent += int(absent.sum())
        report.low_cover += int(low.sum())
        sequences.append(Sequence(name=folder.name, boxes=boxes, frame_paths=[str(p) for p in frames]))
    if visible:
        report.notes.append("frames marked absent but with cover > 0, left out here while ExperimentGOT10k counts "
                            f"them: {', '.join(visible)}")
    return sequences
