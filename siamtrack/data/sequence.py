"""A video sequence with per-frame ground truth (numpy only, no torch)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np


class FrameReadError(OSError):
    """An image file that exists but does not decode: corrupt, truncated, or not an image."""


def read_frame(path: str | Path) -> np.ndarray:
    """Decode an image file, refusing one that is cut short.

    ``cv2.imread`` returns ``None`` for a file it cannot decode, but for a JPEG
    cut short it returns a partly grey image and only prints a libjpeg warning,
    which would train on (or evaluate) a broken frame without a word. A JPEG
    whose last scan header (``FF DA``) is not followed by an end-of-image
    marker (``FF D9``) is refused: entropy-coded data cannot hold either
    marker (a data byte ``FF`` is always stuffed), an EXIF thumbnail's markers
    come before the main image's scan, and bytes appended after the end of the
    image do not hide it.

    Args:
        path: Image file (any format cv2 reads; EXIF orientation applied as by ``cv2.imread``).

    Returns:
        ``[H, W, 3]`` uint8 BGR.

    Raises:
        FileNotFoundError: if the file is missing (naming it).
        FrameReadError: if it does not decode or is a truncated JPEG (naming it).
    """
    try:
        data = Path(path).read_bytes()
    except FileNotFoundError:
        raise FileNotFoundError(f"frame file not found: {path}") from None
    if data[:3] == b"\xff\xd8\xff" and data.rfind(b"\xff\xd9") < data.rfind(b"\xff\xda"):
        raise FrameReadError(f"truncated JPEG (no end-of-image marker after the last scan): {path}")
    image = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
    if image is None:
        raise FrameReadError(f"cannot decode image file (corrupt or not an image): {path}")
    return image


@dataclass
class Sequence:
    """A clip of frames and one ``(x, y, w, h)`` ground-truth box per frame.

    Frames live either in memory or a video file (``frames``: a list, e.g. synthetic
    clips, or a list-like :class:`~siamtrack.data.video.VideoFrames` decoding on
    demand) or in image files (``frame_paths``, real datasets); :meth:`frame` hides
    the difference.

    Attributes:
        name: Sequence name, unique within a benchmark.
        boxes: ``[T, 4]`` float64 ground truth; a row of NaN marks a frame
            where the target is absent or unannotated.
        attributes: Tags such as ``"scale_variation"`` or ``"occlusion"``.
        frames: ``T`` arrays ``[H, W, 3]`` uint8 BGR (a list, or list-like: ``len``,
            indexing, slicing), or ``None``.
        frame_paths: ``T`` image paths, or ``None``.
        meta: Where the clip came from, as plain JSON-ready data (e.g. the
            photos a photo-benchmark clip was cut from); empty by default.
    """

    name: str
    boxes: np.ndarray
    attributes: tuple[str, ...] = ()
    frames: list[np.ndarray] | None = None
    frame_paths: list[str] | None = field(default=None)
    meta: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.boxes = np.asarray(self.boxes, dtype=np.float64).reshape(-1, 4)
        n = len(self.frames) if self.frames is not None else len(self.frame_paths or [])
        if (self.frames is None) == (self.frame_paths is None):
            raise ValueError(f"sequence {self.name!r}: give exactly one of frames or frame_paths")
        if n != len(self.boxes):
            raise ValueError(f"sequence {self.name!r}: {n} frames but {len(self.boxes)} boxes")

    def __len__(self) -> int:
        return len(self.boxes)

    def frame(self, index: int) -> np.ndarray:
        """Frame ``index`` as ``[H, W, 3]`` uint8 BGR.

        Raises:
            FileNotFoundError: if an on-disk frame is missing.
            FrameReadError: if it does not decode or is a truncated JPEG (see :func:`read_frame`).
        """
        if self.frames is not None:
            return self.frames[index]
        try:
            return read_frame(self.frame_paths[index])
        except (FileNotFoundError, FrameReadError) as err:  # same type, message prefixed with the sequence
            raise type(err)(f"sequence {self.name!r}: {err}") from None

    def starting_at(self, start: int) -> "Sequence":
        """The same clip from frame ``start`` on (name, tags and ``meta`` kept; frames not copied)."""
        return Sequence(name=self.name, boxes=self.boxes[start:], attributes=self.attributes,
                        frames=None if self.frames is None else self.frames[start:],
                        frame_paths=None if self.frame_paths is None else self.frame_paths[start:], meta=self.meta)
