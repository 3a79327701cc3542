"""What every reader shares: the annotation parsers, their error, the load report (numpy + stdlib).

Parsers name the file and the 1-based line of a malformed entry
(:class:`AnnotationError`); readers count what they read, blank out and skip
in a :class:`LoadReport`.
"""

from __future__ import annotations

import logging
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from siamtrack.geometry import MAX_COORDINATE
from siamtrack.image_files import IMAGE_SUFFIXES, list_image_files

__all__ = ["AnnotationError", "LoadReport", "split_fields", "read_text", "parse_boxes", "read_label_file",
           "read_flag_file", "check_count", "require_frames"]

_SEPARATORS = re.compile(r"[,\s]+")


class AnnotationError(ValueError):
    """A malformed annotation file; the message names the file and the line."""


@dataclass
class LoadReport:
    """What a reader read, skipped or blanked out, logged by the pair sampler and ``siamtrack-eval`` at start-up.

    Still images (COCO) count each annotated box as a one-frame track:
    ``sequences`` is the number of boxes read, ``frames`` the number of images.

    Attributes:
        sequences: Tracks read (COCO: boxes).
        frames: Frames over all tracks (COCO: images listed).
        absent: Frames marked absent (absence label, NaN line, zero-size box,
            LaSOT occlusion / out-of-view flag; COCO: zero-size boxes).
        low_cover: GOT-10k frames blanked because ``cover`` was below the threshold.
        hidden: LaSOT frames flagged fully occluded or out of view (counted in ``absent`` too).
        crowd: COCO boxes left out because ``iscrowd`` is 1.
        notes: Free-form remarks (e.g. folders without annotations, departures from a toolkit).
    """

    sequences: int = 0
    frames: int = 0
    absent: int = 0
    low_cover: int = 0
    hidden: int = 0
    crowd: int = 0
    notes: list[str] = field(default_factory=list)

    def log(self, logger: logging.Logger, summary: str) -> None:
        """``summary`` (what was read, used and skipped), then each note on its own line, at INFO level."""
        logger.info(summary)
        for note in self.notes:
            logger.info(f"  note: {note}")


def split_fields(text: str) -> list[str]:
    """The fields of ``text`` separated by commas, tabs or spaces, in any mix (OTB mixes them)."""
    return [f for f in _SEPARATORS.split(text.strip()) if f]


def read_text(path: str | Path) -> str:
    """An annotation or list file's text, which must be UTF-8 (ASCII is).

    Raises:
        AnnotationError: naming the file and the 1-based line of the first byte that is not UTF-8
            (e.g. a Latin-1 ``é``), and what to do.
    """
    path = Path(path)
    data = path.read_bytes()
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as err:
        line = data.count(b"\n", 0, err.start) + 1
        raise AnnotationError(f"{path}: line {line}: byte {data[err.start]:#04x} is not UTF-8 text ({err.reason}); "
                              "save the file as UTF-8 (e.g. iconv -f latin1 -t utf-8)") from None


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
            entry (field count, non-numeric, non-finite or absurd value beyond
            ``±MAX_COORDINATE`` pixels, negative size) or text that is not UTF-8.
        FileNotFoundError: if the file is missing.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"annotation file not found: {path}")
    rows = []
    for lineno, line in enumerate(read_text(path).splitlines(), start=1):
        text = line.strip()
        if not text:
            continue
        fields_ = split_fields(text)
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
        if np.abs(values).max() > MAX_COORDINATE:
            raise AnnotationError(f"{path}: line {lineno}: value {np.abs(values).max():g} lies beyond "
                                  f"±{MAX_COORDINATE:g} pixels in {line[:80]!r}; no frame is that large")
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
    for lineno, line in enumerate(read_text(path).splitlines(), start=1):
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


def read_flag_file(path: str | Path, count: int) -> np.ndarray:
    """Read a LaSOT flag file (``full_occlusion.txt``, ``out_of_view.txt``): 0/1 per frame.

    The official files hold one line of comma-separated flags; flags spread
    over several lines, or separated by whitespace, are read too. A trailing
    comma at the end of a line is allowed, an empty field elsewhere is not.

    Args:
        path: The file.
        count: Expected number of flags (frames).

    Returns:
        ``[count]`` bool, True where flagged.

    Raises:
        AnnotationError: naming the file and 1-based line of a value other than
            0 or 1 or an empty field, or the file on a wrong count of flags.
    """
    path = Path(path)
    flags: list[bool] = []
    for lineno, line in enumerate(read_text(path).splitlines(), start=1):
        text = line.strip()
        if not text:
            continue
        tokens = [t.strip() for t in text.split(",")] if "," in text else text.split()
        if tokens[-1] == "":
            tokens.pop()
        for k, tok in enumerate(tokens, start=1):
            if tok not in ("0", "1"):
                what = "an empty field" if tok == "" else repr(tok)
                raise AnnotationError(f"{path}: line {lineno}: field {k} (frame {len(flags) + 1}) is {what}; "
                                      "expected 0 or 1")
            flags.append(tok == "1")
    if len(flags) != count:
        raise AnnotationError(f"{path}: {len(flags)} flags for {count} frames (one 0/1 flag per frame expected)")
    return np.asarray(flags, bool)


def check_count(gt_path: Path, boxes: np.ndarray, frames: list, frame_dir: Path) -> None:
    """Refuse a ground truth with fewer or more boxes than ``frame_dir`` has frames (naming both)."""
    if len(boxes) < len(frames):
        raise AnnotationError(f"{gt_path}: fewer boxes ({len(boxes)}) than frames ({len(frames)}) in {frame_dir}")
    if len(boxes) > len(frames):
        raise AnnotationError(f"{gt_path}: more boxes ({len(boxes)}) than frames ({len(frames)}) in {frame_dir}; "
                              "a frame file is missing?")


def require_frames(frame_dir: Path) -> list[Path]:
    """The image files of ``frame_dir`` in natural order (:mod:`siamtrack.image_files`).

    Raises:
        FileNotFoundError: if the folder is missing or holds no image file (naming it and the suffixes).
    """
    frames = list_image_files(frame_dir)
    if not frames:
        raise FileNotFoundError(f"{frame_dir}: no {'/'.join(IMAGE_SUFFIXES)} frames")
    return frames
