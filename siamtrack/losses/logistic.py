"""SiamFC's balanced logistic loss (eq. 3.3–3.4)."""

from __future__ import annotations

import torch
import torch.nn.functional as F


def balanced_logistic_loss(logits: torch.Tensor, labels: torch.Tensor, weights: torch.Tensor) -> torch.Tensor:
    """SiamFC's logistic loss ``ℓ(y, v) = log(1 + exp(−y v))`` averaged over the map (eq. 3.3–3.4).

    With ``y = 2·label − 1`` this equals binary cross-entropy with logits,
    which is what is computed (the numerically stable form). Computed in fp32
    whatever the autocast dtype of ``logits``.

    Args:
        logits: ``[B, 1, R, R]`` response logits ``v``.
        labels: ``[B, 1, R, R]`` targets in ``{0, 1}``.
        weights: ``[B, 1, R, R]`` per-cell weights, each map summing to 1
            (see :func:`siamtrack.targets.score_maps.balanced_weights`).

    Returns:
        Scalar: the weighted loss averaged over the batch.
    """
    per_cell = F.binary_cross_entropy_with_logits(logits.float(), labels.float(), reduction="none")
    return (per_cell * weights).sum() / logits.shape[0]
