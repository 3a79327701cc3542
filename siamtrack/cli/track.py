"""``siamtrack-track``: track one target through a video with an exported bundle.

::

    siamtrack-track bundle=exported/<name> input=clip.mp4 box=[x,y,w,h] output=out/

writes into ``output``:

- ``boxes.txt``: one ``x,y,w,h`` line per frame (frame 0 = the given box), OTB style, ``%.2f``;
- ``scores.txt``: one score per frame (frame 0: ``nan``, nothing was searched);
- ``tracked.mp4``: the frames with the boxes drawn (codec ``mp4v``).

Only the tracking calls (``init``/``update``) are timed for the reported FPS:
decoding, drawing and video writing are left out. This module imports the
torch-free runtime only.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable

import numpy as np
from omegaconf import OmegaConf
from tqdm import tqdm

from siamtrack.cli._hydra import run_hydra
from siamtrack.geometry import validate_box
from siamtrack.runtime import Tracker, load_tracker
from siamtrack.runtime.video import FrameReader, VideoSink, draw_box

__all__ = ["TrackResult", "parse_box", "track_frames", "write_results", "main"]


@dataclass
class TrackResult:
    """Output of :func:`track_frames`.

    Attributes:
        boxes: ``[T, 4]`` float64 ``(x, y, w, h)``; row 0 is the initial box.
        scores: ``[T]`` float64; ``nan`` for frame 0.
        seconds: Time spent inside ``tracker.init``/``tracker.update``.
    """

    boxes: np.ndarray
    scores: np.ndarray
    seconds: float = 0.0

    @property
    def fps(self) -> float:
        """Frames per second of tracking time (all frames, init included)."""
        return len(self.boxes) / self.seconds if self.seconds > 0 else float("inf")


def parse_box(box) -> np.ndarray:
    """``[x, y, w, h]`` from a list/ListConfig or a ``"x,y,w,h"`` string.

    Raises:
        ValueError: if it is not four finite numbers with positive size.
    """
    if isinstance(box, str):
        parts = [v for v in box.replace("[", " ").replace("]", " ").replace(",", " ").split() if v]
        try:
            box = [float(v) for v in parts]
        except ValueError as err:
            raise ValueError(f"box must be x,y,w,h numbers, got {box!r}") from err
    return validate_box(list(box), "box")


def track_frames(tracker: Tracker, frames: Iterable[np.ndarray], box, on_frame=None) -> TrackResult:
    """Run ``tracker`` over ``frames``, starting from ``box`` on the first frame.

    Args:
        tracker: Any runtime tracker.
        frames: Iterable of ``[H, W, 3]`` uint8 BGR frames.
        box: Initial ``(x, y, w, h)``.
        on_frame: Optional ``callback(index, frame, box, score)`` after each frame.

    Returns:
        :class:`TrackResult`.

    Raises:
        ValueError: if ``frames`` is empty.
    """
    boxes: list[np.ndarray] = []
    scores: list[float] = []
    seconds = 0.0
    for index, frame in enumerate(frames):
        start = time.perf_counter()
        if index == 0:
            tracker.init(frame, box)
            result, score = validate_box(box), float("nan")
        else:
            result, score = tracker.update(frame)
        seconds += time.perf_counter() - start
        boxes.append(np.asarray(result, dtype=np.float64))
        scores.append(score)
        if on_frame is not None:
            on_frame(index, frame, result, score)
    if not boxes:
        raise ValueError("no frames to track")
    return TrackResult(np.stack(boxes), np.asarray(scores, dtype=np.float64), seconds)


def write_results(result: TrackResult, output: Path) -> None:
    """Write ``boxes.txt`` (``%.2f``, comma-separated) and ``scores.txt`` into ``output``."""
    np.savetxt(output / "boxes.txt", result.boxes, fmt="%.2f", delimiter=",")
    np.savetxt(output / "scores.txt", result.scores, fmt="%.6f")


def _track(cfg) -> None:
    """Hydra task: see the module docstring."""
    missing = sorted(OmegaConf.missing_keys(cfg))
    if missing:
        raise ValueError(f"missing required setting(s) {', '.join(missing)}; usage: siamtrack-track "
                         "bundle=exported/<name> input=<video|folder> box=[x,y,w,h] output=<dir>")
    box = parse_box(cfg.box)
    reader = FrameReader(cfg.input)
    output = Path(cfg.output)
    output.mkdir(parents=True, exist_ok=True)
    providers = list(cfg.providers) if cfg.get("providers") else None
    tracker = load_tracker(cfg.bundle, providers=providers, threads=cfg.threads)

    progress = tqdm(total=len(reader) or None, unit="frame", disable=not cfg.show_progress)
    with VideoSink(output / "tracked.mp4", fps=reader.fps) as sink:
        def on_frame(index: int, frame: np.ndarray, result: np.ndarray, score: float) -> None:
            label = "init" if index == 0 else f"{score:.3f}"
            sink.write(draw_box(frame.copy(), result, label=label))
            progress.update(1)

        try:
            result = track_frames(tracker, reader, box, on_frame)
        finally:
            progress.close()
    write_results(result, output)
    print(f"tracked {len(result.boxes)} frames at {result.fps:.1f} FPS (tracking time only); "
          f"results in {output}")


def main() -> None:
    """Console-script entry point (``siamtrack-track``)."""
    run_hydra(_track, "track")


if __name__ == "__main__":
    main()
