"""A video sequence with per-frame ground truth (numpy only, no torch)."""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np


@dataclass
class Sequence:
    """A clip of frames and one ``(x, y, w, h)`` ground-truth box per frame.

    Frames live either in memory (``frames``, synthetic clips) or on disk
    (``frame_paths``, real datasets); :meth:`frame` hides the difference.

    Attributes:
        name: Sequence name, unique within a benchmark.
        boxes: ``[T, 4]`` float64 ground truth; a row of NaN marks a frame
            where the target is absent or unannotated.
        attributes: Tags such as ``"scale_variation"`` or ``"occlusion"``.
        frames: ``T`` arrays ``[H, W, 3]`` uint8 BGR, or ``None``.
        frame_paths: ``T`` image paths, or ``None``.
    """

    name: str
    boxes: np.ndarray
    attributes: tuple[str, ...] = ()
    frames: list[np.ndarray] | None = None
    frame_paths: list[str] | None = field(default=None)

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
            FileNotFoundError: if an on-disk frame is missing or unreadable.
        """
        if self.frames is not None:
            return self.frames[index]
        path = self.frame_paths[index]
        image = cv2.imread(path, cv2.IMREAD_COLOR)
        if image is None:
            raise FileNotFoundError(f"sequence {self.name!r}: cannot read frame {path}")
        return image
