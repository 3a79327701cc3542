"""Reading frames from a video file or an image folder, and writing annotated video.

numpy + cv2 only, so the tracking CLI and the evaluation code can share it
without pulling in torch.
"""

from __future__ import annotations

from pathlib import Path
from typing import Iterator

import cv2
import numpy as np

from siamtrack.image_files import IMAGE_SUFFIXES, list_image_files

__all__ = ["TARGET_COLOURS", "BAD_FRAME_POLICIES", "FrameError", "FrameReader", "decode_image", "draw_box",
           "target_colour", "VideoSink"]

#: Frame rate assumed when a source does not report one (image folders).
DEFAULT_FPS = 30.0

#: What :class:`FrameReader` does with a frame that does not decode completely.
BAD_FRAME_POLICIES = ("error", "skip")

_JPEG_SUFFIXES = (".jpg", ".jpeg")


class FrameError(ValueError):
    """A frame of the input could not be decoded (completely)."""


def _jpeg_complete(data: bytes) -> bool:
    # Entropy-coded data escapes 0xFF as FF 00, so an FF D9 (end of image) after the last
    # start-of-scan (FF DA) is the real end marker; a truncated file has none. cv2 decodes
    # such a file anyway (grey lower part, a libjpeg warning on stderr and no error).
    last_scan = data.rfind(b"\xff\xda")
    return last_scan >= 0 and data.find(b"\xff\xd9", last_scan + 2) >= 0


def decode_image(path: str | Path) -> np.ndarray:
    """Read one image file as ``[H, W, 3]`` uint8 BGR, refusing an undecodable or truncated one.

    Raises:
        FrameError: naming the file, when cv2 cannot decode it or a JPEG ends
            before its end-of-image marker (cut short by a copy or a crash).
    """
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as err:
        raise FrameError(f"cannot read image {path}: {err}") from err
    image = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR) if data else None
    if image is None:
        raise FrameError(f"cannot decode image {path} (empty, corrupt or not an image)")
    if path.suffix.lower() in _JPEG_SUFFIXES and not _jpeg_complete(data):
        raise FrameError(f"image {path} is a truncated JPEG (no end-of-image marker after its last scan)")
    return image


class FrameReader:
    """Iterate ``[H, W, 3]`` uint8 BGR frames of a video file or an image folder.

    Every image of a folder is checked as it is decoded (:func:`decode_image`:
    unreadable files and truncated JPEGs). With ``on_bad_frame="error"`` such a
    frame raises :class:`FrameError` naming the file; with ``"skip"`` it is left
    out and recorded in :attr:`skipped` (the first frame is never skipped: the
    initial box refers to it). A video that stops decoding before the frame
    count its container reports ends early; :attr:`decoded` then says how many
    frames came out.

    Args:
        source: Path to a video file (read with ``cv2.VideoCapture``) or to a
            folder of images (:func:`~siamtrack.image_files.list_image_files`: natural order).
        on_bad_frame: ``"error"`` or ``"skip"``.

    Raises:
        FileNotFoundError: if ``source`` does not exist.
        ValueError: if it holds no frames (empty folder, unreadable video) or
            ``on_bad_frame`` is unknown.
    """

    def __init__(self, source: str | Path, on_bad_frame: str = "error") -> None:
        if on_bad_frame not in BAD_FRAME_POLICIES:
            raise ValueError(f"on_bad_frame={on_bad_frame!r}; expected one of {BAD_FRAME_POLICIES}")
        self.on_bad_frame = on_bad_frame
        self.skipped: list[Path] = []
        self.decoded = 0
        self.source = Path(source)
        if not self.source.exists():
            raise FileNotFoundError(f"input {self.source} does not exist (expected a video file "
                                    "or a folder of images)")
        self.is_folder = self.source.is_dir()
        self.files: list[Path] = []
        if self.is_folder:
            self.files = list_image_files(self.source)
            if not self.files:
                raise ValueError(f"input folder {self.source} holds no images "
                                 f"(looked for {', '.join(IMAGE_SUFFIXES)})")
            self.fps = DEFAULT_FPS
            self._count = len(self.files)
        else:
            capture = self._open_capture()
            fps = capture.get(cv2.CAP_PROP_FPS)
            self.fps = float(fps) if fps and np.isfinite(fps) and fps > 0 else DEFAULT_FPS
            self._count = max(int(capture.get(cv2.CAP_PROP_FRAME_COUNT)), 0)
            ok, _ = capture.read()
            capture.release()
            if not ok:
                raise ValueError(f"input video {self.source} has no readable frames")

    def _open_capture(self) -> cv2.VideoCapture:
        capture = cv2.VideoCapture(str(self.source))
        if not capture.isOpened():
            raise ValueError(f"cannot open {self.source} as a video (and it is not a folder)")
        return capture

    def __len__(self) -> int:
        """Number of frames (exact for folders; the container's count for videos, may be 0)."""
        return self._count

    def __iter__(self) -> Iterator[np.ndarray]:
        if self.is_folder:
            yield from self._iter_files()
        else:
            yield from self._iter_video()

    def _iter_files(self) -> Iterator[np.ndarray]:
        self.skipped, self.decoded = [], 0
        for index, path in enumerate(self.files):
            try:
                image = decode_image(path)
            except FrameError as err:
                if self.on_bad_frame == "error" or self.decoded == 0:
                    why = ("the initial box refers to it" if self.on_bad_frame == "skip" else
                           "pass on_bad_frame=skip to leave such frames out")
                    raise FrameError(f"frame {index}: {err}; {why}") from err
                self.skipped.append(path)
                continue
            self.decoded += 1
            yield image

    def _iter_video(self) -> Iterator[np.ndarray]:
        self.skipped, self.decoded = [], 0
        capture = self._open_capture()
        try:
            while True:
                ok, frame = capture.read()
                if not ok:
                    return
                self.decoded += 1
                yield frame
        finally:
            capture.release()


#: BGR colours for targets 0, 1, 2, ... (green first, as the single-target output), then repeating.
TARGET_COLOURS: tuple[tuple[int, int, int], ...] = (
    (0, 255, 0), (0, 0, 255), (255, 128, 0), (0, 215, 255), (255, 0, 255), (255, 255, 0),
    (128, 0, 255), (0, 128, 255), (128, 255, 128), (255, 255, 255),
)


def target_colour(index: int) -> tuple[int, int, int]:
    """BGR colour of target ``index`` (0-based) in :data:`TARGET_COLOURS`, cycling past its end."""
    return TARGET_COLOURS[int(index) % len(TARGET_COLOURS)]


def draw_box(frame: np.ndarray, box, colour: tuple[int, int, int] = (0, 255, 0), thickness: int = 2,
             label: str | None = None) -> np.ndarray:
    """Draw an ``(x, y, w, h)`` box (and an optional label) on ``frame`` in place.

    Args:
        frame: ``[H, W, 3]`` uint8 BGR image, modified in place.
        box: ``(x, y, w, h)`` continuous coordinates.
        colour: BGR colour.
        thickness: Line width in pixels.
        label: Text written above the box.

    Returns:
        ``frame``.
    """
    x, y, w, h = (float(v) for v in box)
    # Pixel i covers [i, i+1), so [x, x + w) ends on pixel round(x + w) - 1.
    p1 = (int(round(x)), int(round(y)))
    p2 = (int(round(x + w)) - 1, int(round(y + h)) - 1)
    cv2.rectangle(frame, p1, p2, colour, thickness)
    if label:
        cv2.putText(frame, label, (p1[0], max(p1[1] - 5, 12)), cv2.FONT_HERSHEY_SIMPLEX, 0.5,
                    colour, 1, cv2.LINE_AA)
    return frame


class VideoSink:
    """Write BGR frames to an ``.mp4`` (codec ``mp4v``), opened on the first frame.

    Frames whose size differs from the first one are resized to it, since
    ``cv2.VideoWriter`` silently drops them otherwise.

    Args:
        path: Output file.
        fps: Frame rate.
    """

    def __init__(self, path: str | Path, fps: float = DEFAULT_FPS) -> None:
        self.path = Path(path)
        self.fps = float(fps)
        self._writer: cv2.VideoWriter | None = None
        self._size: tuple[int, int] | None = None

    def write(self, frame: np.ndarray) -> None:
        """Append one ``[H, W, 3]`` uint8 BGR frame.

        Raises:
            RuntimeError: if cv2 cannot open a writer for the path.
        """
        if self._writer is None:
            self._size = (frame.shape[1], frame.shape[0])
            self._writer = cv2.VideoWriter(str(self.path), cv2.VideoWriter_fourcc(*"mp4v"),
                                           self.fps, self._size)
            if not self._writer.isOpened():
                raise RuntimeError(f"cannot open video writer for {self.path} (codec mp4v)")
        if (frame.shape[1], frame.shape[0]) != self._size:
            frame = cv2.resize(frame, self._size, interpolation=cv2.INTER_AREA)
        self._writer.write(frame)

    def close(self) -> None:
        """Finish the file."""
        if self._writer is not None:
            self._writer.release()
            self._writer = None

    def __enter__(self) -> "VideoSink":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
