"""Small image helpers shared by the classical trackers and the eval baselines (numpy + cv2 only).

Coordinates follow :mod:`siamtrack.geometry`: pixel ``i`` covers ``[i, i + 1)``,
so its centre is at ``i + 0.5``.
"""

from __future__ import annotations

import cv2
import numpy as np

__all__ = ["to_gray", "patch", "subpixel_offset"]


def to_gray(frame: np.ndarray) -> np.ndarray:
    """``[H, W, 3]`` BGR or ``[H, W]`` uint8 frame → ``[H, W]`` uint8 grey."""
    frame = np.asarray(frame)
    if frame.dtype != np.uint8 or frame.ndim not in (2, 3) or (frame.ndim == 3 and frame.shape[2] != 3):
        raise ValueError(f"frame must be [H, W, 3] (BGR) or [H, W] uint8, got {frame.shape} {frame.dtype}")
    return frame if frame.ndim == 2 else cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)


def patch(image: np.ndarray, center: np.ndarray, width: int, height: int) -> np.ndarray:
    """``[height, width(, C)]`` patch of ``image`` centred at a continuous-coordinate ``center``.

    ``cv2.getRectSubPix`` puts pixel centres at integers while siamtrack puts
    them at ``i + 0.5``, hence the half-pixel shift. Outside the frame it
    replicates the border.
    """
    return cv2.getRectSubPix(image, (width, height), (float(center[0]) - 0.5, float(center[1]) - 0.5))


def subpixel_offset(left: float, mid: float, right: float) -> float:
    """Vertex of the parabola through three samples, relative to the middle one (in ``[-0.5, 0.5]``)."""
    denom = left - 2.0 * mid + right
    if not np.isfinite(denom) or denom >= 0:  # not a strict maximum: keep the integer peak
        return 0.0
    return float(np.clip(0.5 * (left - right) / denom, -0.5, 0.5))
