"""Frames of a video file, decoded on demand with cv2 (numpy + cv2, no torch).

A :class:`~siamtrack.data.sequence.Sequence` holds its frames in a list or as
image paths; :class:`VideoFrames` is a third form that reads like a list
(``len``, ``frames[i]``, ``frames[a:b]``) but decodes the frames of a span of
a video file when they are asked for, so a long clip never sits in memory
(the real-video benchmark's fish clips are 1.6 GB decoded).

Decoding reads forward only: trackers ask for frames in order, and seeking by
``CAP_PROP_POS_FRAMES`` is not frame-exact for every codec (MPEG-1, some
MPEG-4 files), so a request for an earlier frame re-opens the file and skips
forward with ``grab`` (no colour conversion). Each thread keeps its own
decoder, so trackers evaluated at once (``siamtrack-eval workers=N``) do not
share a position.
"""

from __future__ import annotations

import functools
import threading
from pathlib import Path

import cv2
import numpy as np

from siamtrack.data.sequence import FrameReadError

__all__ = ["VideoFrames", "count_frames"]


@functools.lru_cache(maxsize=64)
def _count(path: str, size: int, mtime_ns: int) -> int:
    capture = cv2.VideoCapture(path)
    if not capture.isOpened():
        raise FrameReadError(f"cv2 cannot open video {path} (not a video, or no FFmpeg in this OpenCV build)")
    n = 0
    while capture.grab():
        n += 1
    capture.release()
    return n


def count_frames(path: str | Path) -> int:
    """Frames a full decode of ``path`` yields (the container's frame count can be off by one; this is not).

    Cached per file (path, size, modification time): a clip is counted once per process.

    Raises:
        FileNotFoundError: if the file is missing.
        FrameReadError: if cv2 cannot open it.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"video file not found: {path}")
    stat = path.stat()
    return _count(str(path), stat.st_size, stat.st_mtime_ns)


class _Decoder:
    """One thread's open capture and the index of the frame its next ``read`` returns."""

    def __init__(self, path: str) -> None:
        self.path = path
        self.capture: cv2.VideoCapture | None = None
        self.next = 0

    def read(self, index: int) -> np.ndarray | None:
        if self.capture is None or index < self.next:
            if self.capture is not None:
                self.capture.release()
            self.capture = cv2.VideoCapture(self.path)
            self.next = 0
        while self.next < index:  # skip forward without decoding to BGR
            if not self.capture.grab():
                return None
            self.next += 1
        ok, frame = self.capture.read()
        if not ok:
            return None
        self.next += 1
        return frame


class VideoFrames:
    """Frames ``start ... stop - 1`` of a video file, as a read-only list of ``[H, W, 3]`` uint8 BGR arrays.

    Args:
        path: Video file cv2 can decode.
        start: First frame (0-based, in decode order).
        stop: One past the last frame; ``None``: the end of the file (counted once with :func:`count_frames`).

    Raises:
        ValueError: if ``start``/``stop`` do not lie within the file's frames.
    """

    def __init__(self, path: str | Path, start: int = 0, stop: int | None = None) -> None:
        self.path = str(path)
        total = count_frames(self.path)
        stop = total if stop is None else int(stop)
        if not 0 <= int(start) <= stop <= total:
            raise ValueError(f"frames [{start}, {stop}) do not lie within the {total} frames of {self.path}")
        self.start, self.stop = int(start), stop
        self._local = threading.local()

    def __len__(self) -> int:
        return self.stop - self.start

    def __getitem__(self, index: int | slice) -> np.ndarray | VideoFrames:
        """Frame ``index`` (a fresh array: callers may write into it), or a :class:`VideoFrames` for a slice.

        Raises:
            IndexError: outside the span.
            FrameReadError: if the file ends early or a frame does not decode (naming the file and frame).
        """
        if isinstance(index, slice):
            first, last, step = index.indices(len(self))
            if step != 1:
                raise ValueError("VideoFrames slices take no step")
            return VideoFrames(self.path, self.start + first, self.start + max(first, last))
        i = int(index)
        if i < 0:
            i += len(self)
        if not 0 <= i < len(self):
            raise IndexError(f"frame {index} outside the {len(self)} frames of this span of {self.path}")
        decoder = getattr(self._local, "decoder", None)
        if decoder is None:
            decoder = self._local.decoder = _Decoder(self.path)
        frame = decoder.read(self.start + i)
        if frame is None:
            raise FrameReadError(f"{self.path}: frame {self.start + i} does not decode (file cut short or damaged)")
        return frame

    def __iter__(self):
        return (self[i] for i in range(len(self)))

    def __repr__(self) -> str:
        return f"VideoFrames({self.path!r}, start={self.start}, stop={self.stop})"
