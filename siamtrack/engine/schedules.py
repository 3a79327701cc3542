"""Learning-rate schedules (``configs/schedule/*.yaml``): the multiplier of the optimiser's rate per step.

A schedule is a function ``(total_steps, **settings) -> multiplier`` named by a
``_target_`` + ``_partial_`` config; the trainer calls it with
``trainer.max_steps`` and drives every optimiser with
``torch.optim.lr_scheduler.LambdaLR(optimizer, multiplier)``, so step ``t``
trains at ``optim.lr · multiplier(t)``. A new schedule is one function here
(or anywhere importable) plus a YAML naming it.

Every schedule takes a linear warm-up (``warmup_steps``, ``warmup_start``):
for ``t < warmup_steps`` its multiplier is scaled by
``warmup_start + (1 − warmup_start) · t / warmup_steps``, on top of the decay.

The multipliers are closures, not objects: ``LambdaLR.state_dict`` stores an
object's attributes in the checkpoint (and loading would set them back), but
leaves plain functions out, so checkpoints hold only the step count.
"""

from __future__ import annotations

import math
from typing import Callable

from siamtrack.engine.settings import check_int, check_number

__all__ = ["Multiplier", "exponential", "cosine", "with_warmup"]

#: ``multiplier(step) -> factor`` of the optimiser's base learning rate.
Multiplier = Callable[[int], float]


def with_warmup(decay: Multiplier, warmup_steps: int = 0, warmup_start: float = 0.1) -> Multiplier:
    """``decay`` scaled by a linear ramp from ``warmup_start`` to 1 over the first ``warmup_steps`` steps.

    Raises:
        ConfigError: naming ``schedule.warmup_steps`` / ``schedule.warmup_start``.
    """
    check_int(warmup_steps, "schedule.warmup_steps", 0)
    start = check_number(warmup_start, "schedule.warmup_start", 0.0, 1.0, low_open=True)
    if warmup_steps == 0:
        return decay

    def multiplier(t: int) -> float:
        if t >= warmup_steps:
            return decay(t)
        return decay(t) * (start + (1.0 - start) * t / warmup_steps)

    return multiplier


def _end_ratio(lr: float, lr_end: float) -> float:
    check_number(lr, "schedule.lr", 0.0, low_open=True)
    check_number(lr_end, "schedule.lr_end", 0.0, low_open=True)
    return lr_end / lr


def exponential(total_steps: int, lr: float, lr_end: float, warmup_steps: int = 0,
                warmup_start: float = 0.1) -> Multiplier:
    """SiamFC's log-spaced decay: ``(lr_end / lr) ** (t / total_steps)``, constant after ``total_steps``.

    Args:
        total_steps: Steps of the run (``trainer.max_steps``).
        lr: The optimiser's rate (``optim.lr``); only the ratio ``lr_end / lr`` is used.
        lr_end: The rate at ``total_steps`` (``optim.lr_end``).
        warmup_steps: Steps of linear warm-up (0: none), see :func:`with_warmup`.
        warmup_start: Multiplier at step 0 of the warm-up.
    """
    ratio = math.log(_end_ratio(lr, lr_end))
    decay = lambda t: math.exp(ratio * min(t, total_steps) / max(total_steps, 1))  # noqa: E731
    return with_warmup(decay, warmup_steps, warmup_start)


def cosine(total_steps: int, lr: float, lr_end: float, warmup_steps: int = 0,
           warmup_start: float = 0.1) -> Multiplier:
    """Half-cosine decay from ``lr`` to ``lr_end`` over ``total_steps`` (SGDR without restarts).

    ``multiplier(t) = e + (1 − e) · (1 + cos(π · t / total_steps)) / 2`` with
    ``e = lr_end / lr``; constant after ``total_steps``. Arguments as :func:`exponential`.
    """
    end = _end_ratio(lr, lr_end)

    def decay(t: int) -> float:
        progress = min(t, total_steps) / max(total_steps, 1)
        return end + (1.0 - end) * 0.5 * (1.0 + math.cos(math.pi * progress))

    return with_warmup(decay, warmup_steps, warmup_start)
