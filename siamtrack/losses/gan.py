"""ALTO's adversarial and soft-location losses (thesis eq. 3.11–3.15).

All terms use the numerically stable BCE-with-logits forms: with ``D = sigmoid(l)``,
``−log D = softplus(−l)`` and ``−log(1 − D) = softplus(l)``. Every loss takes
an optional per-sample ``weight`` (``[B]``, e.g. 0 for negative pairs whose
search crop holds no target) and averages over the weighted samples; a batch
whose weights are all 0 gives a loss of 0 with zero gradients rather than NaN.
Computed in fp32 whatever the autocast dtype of the inputs.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F


def weighted_mean(values: torch.Tensor, weight: torch.Tensor | None) -> torch.Tensor:
    """Mean of ``[B]`` values over ``[B]`` weights (plain mean when ``weight`` is None).

    Returns:
        fp32 scalar; 0 when every weight is 0.
    """
    values = values.float()
    if weight is None:
        return values.mean()
    weight = weight.to(values)
    return (values * weight).sum() / weight.sum().clamp(min=1e-12)


def discriminator_loss(real_logits: torch.Tensor, fake_logits: torch.Tensor,
                       weight: torch.Tensor | None = None) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """``L_D = −log D(real) − log(1 − D(fake))`` (eq. 3.14–3.15).

    Args:
        real_logits: ``[B]`` D's logits on real patches.
        fake_logits: ``[B]`` D's logits on generated patches (detached from G by the caller).
        weight: Optional ``[B]`` per-pair weights.

    Returns:
        ``(L_D, {"real": −log D(real), "fake": −log(1 − D(fake))})``, scalars.
    """
    real = weighted_mean(F.softplus(-real_logits.float()), weight)
    fake = weighted_mean(F.softplus(fake_logits.float()), weight)
    return real + fake, {"real": real, "fake": fake}


def generator_adversarial_loss(fake_logits: torch.Tensor, weight: torch.Tensor | None = None) -> torch.Tensor:
    """G's adversarial term ``−log D(G(z, x))`` (eq. 3.11; the non-saturating form).

    Args:
        fake_logits: ``[B]`` D's logits on generated patches (not detached).
        weight: Optional ``[B]`` per-pair weights.

    Returns:
        Scalar loss.
    """
    return weighted_mean(F.softplus(-fake_logits.float()), weight)


def soft_location_mse(predicted: torch.Tensor, target: torch.Tensor, scale: float = 1.0,
                      weight: torch.Tensor | None = None) -> torch.Tensor:
    """``MSE(predicted centre, true centre)`` (eq. 3.12), in units of ``scale`` pixels.

    Dividing by ``scale`` (the response stride) keeps the term's size
    independent of the crop resolution, so one λ serves every backbone.

    Args:
        predicted: ``[B, 2]`` predicted ``(x, y)`` in search-crop pixels.
        target: ``[B, 2]`` true centres in search-crop pixels.
        scale: Pixels per unit of error.
        weight: Optional ``[B]`` per-pair weights.

    Returns:
        Scalar: weighted mean over pairs of the mean over ``x`` and ``y`` of the squared error.
    """
    err = (predicted.float() - target.float()) / scale
    return weighted_mean(err.pow(2).mean(1), weight)
