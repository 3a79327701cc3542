"""SiamRPN losses (Li et al. 2018, eqs. 11–13), outside the model.

Head outputs are read in the anchor order of :mod:`siamtrack.targets.anchors`:
``cls.reshape(B, 2, A)`` and ``loc.reshape(B, 4, A)`` list anchors row
``a · R² + y · R + x``. Everything is computed in fp32 whatever the autocast
dtype of the predictions.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from siamtrack.targets.anchors import anchor_deltas

__all__ = ["REG_LOSSES", "POSITIVE_WEIGHTINGS", "rpn_cls_loss", "rpn_reg_loss", "rpn_loss"]

REG_LOSSES = ("smooth_l1", "l1")
#: How the positives of a batch are averaged: ``batch`` pools them (every positive
#: anchor weighs the same, so a pair whose target fits many anchors outweighs one
#: that fits a single anchor), ``pair`` gives every pair with positives the same
#: total weight (pysot normalises its regression this way).
POSITIVE_WEIGHTINGS = ("batch", "pair")


def _check_weighting(weighting: str) -> None:
    """Refuses a ``weighting`` outside :data:`POSITIVE_WEIGHTINGS`, whether or not the batch has positives."""
    if weighting not in POSITIVE_WEIGHTINGS:
        raise ValueError(f"positive weighting {weighting!r}; expected one of {POSITIVE_WEIGHTINGS}")


def _mean_over_positives(values: torch.Tensor, pos: torch.Tensor, weighting: str) -> torch.Tensor:
    """Mean of ``values [B, A]`` over the positives ``pos [B, A]``, pooled or pair by pair.

    Args:
        values: Per-anchor loss.
        pos: Boolean mask of the positives (at least one is set).
        weighting: One of :data:`POSITIVE_WEIGHTINGS` (checked by the caller).
    """
    if weighting == "batch":
        return values[pos].mean()
    values = torch.where(pos, values, 0.0)  # a non-positive's target may be huge
    count = pos.sum(dim=1)
    has = count > 0
    return (values.sum(dim=1)[has] / count[has]).mean()


def rpn_cls_loss(cls: torch.Tensor, labels: torch.Tensor, weighting: str = "batch") -> torch.Tensor:
    """Balanced classification loss: NLL after a log-softmax over (background, foreground).

    The mean NLL of the sampled positives and that of the sampled negatives
    carry half the loss each; a class with no sample in the batch contributes
    0 (pysot's convention). Negatives are pooled over the batch; positives as
    ``weighting`` says.

    Args:
        cls: ``[B, 2k, R, R]`` logits, channel ``c · k + a``.
        labels: ``[B, A]`` in ``{1, 0, −1}`` (``A = k · R²``; −1 is ignored).
        weighting: How positives are averaged, one of :data:`POSITIVE_WEIGHTINGS`.

    Returns:
        Scalar loss.
    """
    _check_weighting(weighting)
    logp = F.log_softmax(cls.float().reshape(cls.shape[0], 2, -1), dim=1)  # [B, 2, A]
    if logp.shape[-1] != labels.shape[-1]:
        raise ValueError(f"cls has {logp.shape[-1]} anchors per map, labels {labels.shape[-1]}")
    loss = logp.new_zeros(())
    neg, pos = labels == 0, labels == 1
    if neg.any():
        loss = loss - 0.5 * logp[:, 0][neg].mean()
    if pos.any():
        loss = loss - 0.5 * _mean_over_positives(logp[:, 1], pos, weighting)
    return loss


def rpn_reg_loss(loc: torch.Tensor, deltas: torch.Tensor, labels: torch.Tensor, kind: str = "smooth_l1",
                 sigma: float = 3.0, weighting: str = "batch") -> torch.Tensor:
    """Regression loss on the positives only (eq. 13), normalised by their count.

    Per positive anchor the loss of its four coordinates is summed; the sum is
    averaged over the positives as ``weighting`` says: over the batch's
    positives (``batch``), or over each pair's and then over the pairs that
    have any (``pair``). 0 when there are none. ``smooth_l1`` is ``0.5 σ² x²`` for ``|x| < 1/σ²`` and
    ``|x| − 0.5/σ²`` beyond (Faster R-CNN's form; σ = 3 is its RPN setting);
    ``l1`` is ``|x|`` (pysot).

    Args:
        loc: ``[B, 4k, R, R]`` predicted ``(dx, dy, dw, dh)``, channel ``j · k + a``.
        deltas: ``[B, A, 4]`` targets.
        labels: ``[B, A]``; 1 marks the positives.
        kind: ``smooth_l1`` or ``l1``.
        sigma: σ of the smooth-L1.
        weighting: How positives are averaged, one of :data:`POSITIVE_WEIGHTINGS`.

    Returns:
        Scalar loss.
    """
    if kind not in REG_LOSSES:
        raise ValueError(f"reg_loss={kind!r}; expected one of {REG_LOSSES}")
    _check_weighting(weighting)
    pred = anchor_deltas(loc)  # [B, A, 4]
    pos = labels == 1
    if not pos.any():
        return pred.sum() * 0.0  # keeps the graph (and DDP's bookkeeping) connected
    # Computed on every anchor so each pair's positives can be averaged; a
    # non-positive's target (possibly huge, e.g. on a negative pair) is replaced
    # and its loss masked out below.
    error = pred - torch.where(pos[..., None], deltas.float(), 0.0)
    if kind == "l1":
        per = error.abs()
    else:
        per = F.smooth_l1_loss(error, torch.zeros_like(error), reduction="none", beta=1.0 / (sigma * sigma))
    return _mean_over_positives(per.sum(dim=-1), pos, weighting)


def rpn_loss(cls: torch.Tensor, loc: torch.Tensor, labels: torch.Tensor, deltas: torch.Tensor,
             reg_weight: float = 1.2, kind: str = "smooth_l1", sigma: float = 3.0,
             weighting: str = "batch") -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """``L = L_cls + λ · L_reg`` (eq. 11).

    Args:
        cls: ``[B, 2k, R, R]`` logits.
        loc: ``[B, 4k, R, R]`` regressions.
        labels: ``[B, A]`` in ``{1, 0, −1}``.
        deltas: ``[B, A, 4]`` regression targets.
        reg_weight: λ (1.2 in SiamRPN/pysot).
        kind: Regression loss, see :func:`rpn_reg_loss`.
        sigma: Smooth-L1 σ.
        weighting: How both losses average the positives, one of :data:`POSITIVE_WEIGHTINGS`.

    Returns:
        ``(total, cls_loss, reg_loss)`` scalars.
    """
    cls_loss = rpn_cls_loss(cls, labels, weighting)
    reg_loss = rpn_reg_loss(loc, deltas, labels, kind, sigma, weighting)
    return cls_loss + reg_weight * reg_loss, cls_loss, reg_loss
