"""Training tasks, one per head type: the family-specific part of a training step.

:mod:`~siamtrack.engine.tasks.base` (the :class:`Task` interface),
:mod:`~siamtrack.engine.tasks.scoremap` (SiamFC, SiamResNet22, ensemble, fusion),
:mod:`~siamtrack.engine.tasks.rpn` (SiamRPN) and :mod:`~siamtrack.engine.tasks.alto` (ALTO's GAN).
``configs/model/*.yaml`` name them by their module path (``model.task._target_``).
"""

from __future__ import annotations

import importlib
import pkgutil

from siamtrack.engine.tasks.base import Batch, NonFiniteLossError, Task, check_finite

__all__ = ["Batch", "NonFiniteLossError", "Task", "check_finite", "task_classes", "task_head_type"]


def task_classes() -> dict[str, type[Task]]:
    """Every :class:`Task` class defined so far, by ``<module>.<qualified name>``.

    This package's modules are imported first (a fixed list: its files); a plugin's tasks are
    there once the plugin is loaded. Nothing is imported by a name given here.
    """
    for module in pkgutil.iter_modules(__path__):
        importlib.import_module(f"{__name__}.{module.name}")
    found: dict[str, type[Task]] = {}
    todo = [Task]
    while todo:
        cls = todo.pop()
        found[f"{cls.__module__}.{cls.__qualname__}"] = cls
        todo += cls.__subclasses__()
    return found


def task_head_type(target: str) -> str | None:
    """The ``head_type`` of the task class a stored ``model.task._target_`` names exactly, or ``None``.

    For data read from a checkpoint: the name is only compared with :func:`task_classes`, never imported.
    """
    cls = task_classes().get(target) if isinstance(target, str) else None
    return cls.head_type or None if cls is not None else None
