"""Contact sheets of the real-video benchmark: the ground truth drawn on every k-th frame, to check by eye.

Reads the sequences through the registered reader (``READERS["realvideo"]``),
so a sheet shows exactly what an evaluation sees. Each tile is a crop around
the box (three times its larger side, at least 160 px, the whole frame when
that is smaller), so a small target (a fish in a 1160x938 tank) is seen as
well as a face; a frame where the target is absent shows the whole frame,
marked ``absent``. Writes ``<out>/<sequence>.jpg`` (the committed sheets live
in ``docs/realvideo/``) and, with ``--png``, a PNG beside it.

Usage (clips fetched with ``siamtrack-data fetch realvideo``)::

    python scripts/realvideo_contact_sheet.py                       # every sequence, both splits
    python scripts/realvideo_contact_sheet.py --sequence bikes_cyclist --every 3 --out /tmp/sheets --png
"""

from __future__ import annotations

import argparse
from pathlib import Path

import cv2
import numpy as np

from siamtrack.data.registry import READERS
from siamtrack.data.sequence import Sequence

REPO = Path(__file__).resolve().parents[1]
TILE = 120  # tile height in pixels (small committed sheets; --png for a close look)


def _tile(frame: np.ndarray, box: np.ndarray, label: str) -> np.ndarray:
    """One tile: a crop around ``box`` (or the whole frame), the box drawn in green, ``label`` in the corner."""
    h, w = frame.shape[:2]
    if np.isfinite(box).all():
        side = max(3 * max(box[2], box[3]), 160)
        cw, ch = min(side, w), min(side, h)
        cx, cy = box[0] + box[2] / 2, box[1] + box[3] / 2
        x0 = int(np.clip(cx - cw / 2, 0, w - cw))
        y0 = int(np.clip(cy - ch / 2, 0, h - ch))
        crop = frame[y0:y0 + int(ch), x0:x0 + int(cw)]
    else:
        x0 = y0 = 0
        crop = frame
        label += " absent"
    scale = TILE / crop.shape[0]
    tile = cv2.resize(crop, (max(1, int(round(crop.shape[1] * scale))), TILE), interpolation=cv2.INTER_AREA)
    if np.isfinite(box).all():
        p0 = (int(round((box[0] - x0) * scale)), int(round((box[1] - y0) * scale)))
        p1 = (int(round((box[0] + box[2] - x0) * scale)), int(round((box[1] + box[3] - y0) * scale)))
        cv2.rectangle(tile, p0, p1, (0, 255, 0), 2)
    cv2.putText(tile, label, (4, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 3, cv2.LINE_AA)
    cv2.putText(tile, label, (4, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (255, 255, 255), 1, cv2.LINE_AA)
    return tile


def contact_sheet(seq: Sequence, every: int, width: int = 1000) -> np.ndarray:
    """Tiles of frames ``0, every, 2 * every, ...`` and the last frame of ``seq``, in rows of at most ``width`` px."""
    first = int(seq.meta.get("first", 0))
    indices = sorted({*range(0, len(seq), every), len(seq) - 1})
    tiles = [_tile(seq.frame(i), seq.boxes[i], f"#{first + i}") for i in indices]
    rows, row, used = [], [], 0
    for tile in tiles:
        if row and used + tile.shape[1] > width:
            rows.append(row)
            row, used = [], 0
        row.append(tile)
        used += tile.shape[1] + 2
    rows.append(row)
    lines = []
    for r in rows:
        line = np.hstack(sum(([t, np.full((TILE, 2, 3), 255, np.uint8)] for t in r), [])[:-1])
        lines.append(np.pad(line, ((0, 2), (0, width - line.shape[1]), (0, 0)), constant_values=255))
    title = np.full((22, width, 3), 255, np.uint8)
    text = f"{seq.name} ({seq.meta.get('split')}): {seq.meta.get('target')}; frames {first}-{first + len(seq) - 1}"
    cv2.putText(title, text[:150], (4, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
    return np.vstack([title, *lines])


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sequence", action="append", help="only this sequence (repeatable)")
    parser.add_argument("--every", type=int, default=0,
                        help="frame step (default: about 24 tiles per sequence, at least every 3rd frame)")
    parser.add_argument("--out", default=str(REPO / "docs" / "realvideo"))
    parser.add_argument("--png", action="store_true", help="also write a PNG (lossless, to look at closely)")
    args = parser.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    for split in ("val", "eval"):
        for seq in READERS["realvideo"](split=split):
            if args.sequence and seq.name not in args.sequence:
                continue
            every = args.every or max(3, int(np.ceil(len(seq) / 24)))
            sheet = contact_sheet(seq, every)
            cv2.imwrite(str(out / f"{seq.name}.jpg"), sheet, [cv2.IMWRITE_JPEG_QUALITY, 60])
            if args.png:
                cv2.imwrite(str(out / f"{seq.name}.png"), sheet)
            print(f"{seq.name}: every {every} frames -> {out / seq.name}.jpg")


if __name__ == "__main__":
    main()
