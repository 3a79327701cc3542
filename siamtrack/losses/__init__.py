"""Losses, computed outside the models (DESIGN.md: the model returns predictions only).

:mod:`~siamtrack.losses.logistic` (SiamFC's balanced logistic loss),
:mod:`~siamtrack.losses.rpn` (SiamRPN's classification and regression) and
:mod:`~siamtrack.losses.gan` (ALTO's adversarial and soft-location terms).
"""

from siamtrack.losses.gan import discriminator_loss, generator_adversarial_loss, soft_location_mse, weighted_mean
from siamtrack.losses.logistic import balanced_logistic_loss
from siamtrack.losses.rpn import POSITIVE_WEIGHTINGS, REG_LOSSES, rpn_cls_loss, rpn_loss, rpn_reg_loss

__all__ = ["POSITIVE_WEIGHTINGS", "REG_LOSSES", "balanced_logistic_loss", "discriminator_loss",
           "generator_adversarial_loss", "rpn_cls_loss", "rpn_loss", "rpn_reg_loss", "soft_location_mse",
           "weighted_mean"]
