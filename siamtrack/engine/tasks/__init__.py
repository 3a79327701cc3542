"""Training tasks, one per head type: the family-specific part of a training step.

:mod:`~siamtrack.engine.tasks.base` (the :class:`Task` interface),
:mod:`~siamtrack.engine.tasks.scoremap` (SiamFC, SiamResNet22, ensemble, fusion),
:mod:`~siamtrack.engine.tasks.rpn` (SiamRPN) and :mod:`~siamtrack.engine.tasks.alto` (ALTO's GAN).
``configs/model/*.yaml`` name them by their module path (``model.task._target_``).
"""

from siamtrack.engine.tasks.base import Batch, NonFiniteLossError, Task, check_finite

__all__ = ["Batch", "NonFiniteLossError", "Task", "check_finite"]
