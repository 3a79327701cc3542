"""Score-map labels for SiamFC-family heads (ALTO thesis eq. 3.6, 3.8).

Cell ``u = (j, i)`` of an ``R × R`` response map sits at search-crop point
``S / 2 + (u − (R − 1) / 2) · k`` (``k`` the total stride), so the central cell
lies on the crop centre. A cell is positive when its Euclidean distance to the
target centre, in crop pixels, is at most ``radius`` — i.e. ``k · ‖u − c‖ ≤ R``
with ``c`` the target centre in cells (SiamFC's original uses Euclidean
distance; siamfc-pytorch uses city-block).
"""

from __future__ import annotations

import torch


def cell_positions(response_size: int, search_size: int, stride: int, device=None) -> torch.Tensor:
    """Search-crop coordinate of each response cell along one axis.

    Returns:
        ``[R]`` float32 positions ``S / 2 + (i − (R − 1) / 2) · stride``.
    """
    idx = torch.arange(response_size, dtype=torch.float32, device=device)
    return search_size / 2.0 + (idx - (response_size - 1) / 2.0) * stride


def score_map_labels(boxes: torch.Tensor, response_size: int, search_size: int, stride: int,
                     radius: float) -> torch.Tensor:
    """Binary labels: 1 within ``radius`` crop pixels of the target centre, else 0.

    Args:
        boxes: ``[B, 4]`` targets ``(x, y, w, h)`` in search-crop pixels.
        response_size: Side ``R`` of the response map.
        search_size: Side ``S`` of the search crop.
        stride: Total stride ``k`` of the response map.
        radius: Positive radius ``R`` in crop pixels (SiamFC: 16).

    Returns:
        ``[B, 1, R, R]`` float32 labels in ``{0, 1}``.
    """
    pos = cell_positions(response_size, search_size, stride, boxes.device)
    cx = boxes[:, 0] + boxes[:, 2] / 2
    cy = boxes[:, 1] + boxes[:, 3] / 2
    dx = pos[None, None, :] - cx[:, None, None]
    dy = pos[None, :, None] - cy[:, None, None]
    return ((dx * dx + dy * dy) <= radius * radius).float().unsqueeze(1)


def balanced_weights(labels: torch.Tensor) -> torch.Tensor:
    """Per-cell weights giving positives and negatives half of each map's loss.

    Each map's weights sum to 1: ``0.5 / n_pos`` on positives and
    ``0.5 / n_neg`` on negatives; a map without positives (or negatives) puts
    the whole weight on the other class.

    Args:
        labels: ``[B, 1, R, R]`` labels in ``{0, 1}``.

    Returns:
        ``[B, 1, R, R]`` float32 weights.
    """
    pos = labels > 0.5
    n_pos = pos.flatten(1).sum(1).float().view(-1, 1, 1, 1)
    n_neg = (~pos).flatten(1).sum(1).float().view(-1, 1, 1, 1)
    w_pos = torch.where(n_neg > 0, 0.5, 1.0) / n_pos.clamp(min=1)
    w_neg = torch.where(n_pos > 0, 0.5, 1.0) / n_neg.clamp(min=1)
    return torch.where(pos, w_pos, w_neg)


def inverted_labels(labels: torch.Tensor) -> torch.Tensor:
    """Labels of the ensemble's dissimilarity net (thesis §3.2.1): ``1 − labels``.

    Positives become negatives and vice versa, so :func:`balanced_weights`
    gives every cell the same weight as for ``labels`` (half of each map's
    loss still goes to the cells near the target, half to the rest).

    Args:
        labels: ``[B, 1, R, R]`` labels in ``{0, 1}``.

    Returns:
        ``[B, 1, R, R]`` float32 labels in ``{0, 1}``.
    """
    return 1.0 - labels
