"""Box geometry and SiamFC-style cropping, in numpy and cv2 only.

This module is shared by the training data path and the torch-free runtime, so
it must never import torch.

Coordinate convention (used everywhere in siamtrack): continuous pixel
coordinates with 0-based pixels, where pixel ``i`` covers ``[i, i + 1)`` and
its centre lies at ``i + 0.5``. A box ``(x, y, w, h)`` covers
``[x, x + w) × [y, y + h)``; its centre is ``(x + w / 2, y + h / 2)``. A crop of
side ``s`` (image pixels) centred at ``(cx, cy)`` resized to ``out`` pixels maps
an image point ``X`` to crop point ``(X - cx) · out / s + out / 2``.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

__all__ = [
    "MAX_COORDINATE",
    "validate_box",
    "box_center",
    "context_sizes",
    "crop_square",
    "image_to_crop",
    "iou_xywh",
]


#: Largest |coordinate| of a box, in pixels: beyond any frame (a gigapixel image is 10^5 wide), so a value
#: past it is a typo or an attack (1e30 overflows cv2's drawing; 1e300 prints 300-digit errors).
MAX_COORDINATE = 1e6


def validate_box(box, what: str = "box") -> np.ndarray:
    """Check a ``(x, y, w, h)`` box and return it as a float64 array.

    Args:
        box: Four numbers ``(x, y, w, h)``.
        what: Name used in the error message.

    Returns:
        ``[4]`` float64 array.

    Raises:
        ValueError: if the box does not have four finite numbers within
            ``±MAX_COORDINATE`` pixels or its width or height is not positive.
    """
    arr = np.asarray(box, dtype=np.float64).reshape(-1)
    if arr.shape != (4,):
        raise ValueError(f"{what} must be 4 numbers (x, y, w, h), got shape {np.shape(box)}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{what} must be finite, got {arr.tolist()}")
    if np.abs(arr).max() > MAX_COORDINATE:
        raise ValueError(f"{what} {arr.tolist()} has a value beyond ±{MAX_COORDINATE:g} pixels; give it in pixels "
                         "of the frame")
    if arr[2] <= 0 or arr[3] <= 0:
        raise ValueError(f"{what} must have positive width and height, got w={arr[2]}, h={arr[3]}")
    return arr


def box_center(box: np.ndarray) -> np.ndarray:
    """Centre of ``(x, y, w, h)`` boxes.

    Args:
        box: ``[..., 4]`` boxes.

    Returns:
        ``[..., 2]`` centres ``(cx, cy)``.
    """
    box = np.asarray(box, dtype=np.float64)
    return box[..., :2] + box[..., 2:] / 2.0


def context_sizes(w: float, h: float, context: float = 0.5, exemplar_size: int = 127,
                  search_size: int = 255) -> tuple[float, float]:
    """SiamFC crop sides for a target of size ``w × h``.

    ``p = context · (w + h)`` (SiamFC: ``context = 0.5``, i.e. a quarter of
    ``w + h`` on each side), ``s_z = sqrt((w + p)(h + p))`` and
    ``s_x = s_z · search_size / exemplar_size``.

    Returns:
        ``(s_z, s_x)`` in image pixels.
    """
    p = context * (w + h)
    s_z = math.sqrt((w + p) * (h + p))
    return s_z, s_z * search_size / exemplar_size


def crop_square(image: np.ndarray, center: tuple[float, float], side: float, out_size: int,
                pad_color=None, out: np.ndarray | None = None) -> np.ndarray:
    """Crop a square of ``side`` image pixels centred at ``center`` and resize it.

    Area outside the frame is filled with ``pad_color`` (default: the frame's
    per-channel mean), as SiamFC does. The crop is a single bilinear
    ``cv2.warpAffine``, so sub-pixel centres are honoured exactly.

    Args:
        image: ``[H, W, C]`` or ``[H, W]`` uint8 or float image.
        center: ``(cx, cy)`` in continuous image coordinates.
        side: Side of the square in image pixels (> 0).
        out_size: Output side in pixels.
        pad_color: Per-channel fill value; ``None`` uses the image mean.
        out: Optional preallocated ``[out_size, out_size, C]`` destination.

    Returns:
        ``[out_size, out_size, C]`` (or ``[out_size, out_size]``) array of the
        image's dtype.
    """
    if side <= 0 or not math.isfinite(side):
        raise ValueError(f"crop side must be positive and finite, got {side}")
    scale = side / out_size
    cx, cy = center
    # Destination pixel u (centre u + 0.5) samples image point cx + (u + 0.5 - out/2)·scale,
    # i.e. source pixel index that point − 0.5.
    tx = cx - 0.5 + scale * (0.5 - out_size / 2.0)
    ty = cy - 0.5 + scale * (0.5 - out_size / 2.0)
    matrix = np.array([[scale, 0.0, tx], [0.0, scale, ty]], dtype=np.float64)
    if pad_color is None:
        pad_color = cv2.mean(image)[: (1 if image.ndim == 2 else image.shape[2])]
    border = tuple(float(v) for v in np.atleast_1d(pad_color))
    return cv2.warpAffine(image, matrix, (out_size, out_size), dst=out,
                          flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                          borderMode=cv2.BORDER_CONSTANT, borderValue=border)


def image_to_crop(box: np.ndarray, center: tuple[float, float], side: float, out_size: int) -> np.ndarray:
    """Map ``(x, y, w, h)`` boxes from image coordinates into a crop's coordinates.

    Args:
        box: ``[..., 4]`` boxes in the image.
        center: Crop centre ``(cx, cy)`` in the image.
        side: Crop side in image pixels.
        out_size: Crop side in output pixels.

    Returns:
        ``[..., 4]`` boxes in crop pixels.
    """
    box = np.asarray(box, dtype=np.float64)
    k = out_size / side
    res = np.empty_like(box)
    res[..., 0] = (box[..., 0] - center[0]) * k + out_size / 2.0
    res[..., 1] = (box[..., 1] - center[1]) * k + out_size / 2.0
    res[..., 2:] = box[..., 2:] * k
    return res


def iou_xywh(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Element-wise IoU of ``(x, y, w, h)`` boxes, continuous coordinates (no +1).

    Args:
        a: ``[..., 4]`` boxes.
        b: ``[..., 4]`` boxes (broadcast against ``a``).

    Returns:
        ``[...]`` IoU in ``[0, 1]``; 0 where the union is empty.
    """
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    x1 = np.maximum(a[..., 0], b[..., 0])
    y1 = np.maximum(a[..., 1], b[..., 1])
    x2 = np.minimum(a[..., 0] + a[..., 2], b[..., 0] + b[..., 2])
    y2 = np.minimum(a[..., 1] + a[..., 3], b[..., 1] + b[..., 3])
    inter = np.clip(x2 - x1, 0, None) * np.clip(y2 - y1, 0, None)
    union = a[..., 2] * a[..., 3] + b[..., 2] * b[..., 3] - inter
    with np.errstate(invalid="ignore", divide="ignore"):
        iou = np.where(union > 0, inter / np.where(union > 0, union, 1.0), 0.0)
    return iou
