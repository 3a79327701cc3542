"""Training tasks, one per head type: the family-specific part of a training step.

:mod:`~siamtrack.engine.tasks.base` (the :class:`Task` interface),
:mod:`~siamtrack.engine.tasks.scoremap` (SiamFC, SiamResNet22, ensemble, fusion),
:mod:`~siamtrack.engine.tasks.rpn` (SiamRPN) and :mod:`~siamtrack.engine.tasks.alto` (ALTO's GAN).
``configs/model/*.yaml`` name them by their module path (``model.task._target_``).
"""

from __future__ import annotations

import importlib
import pkgutil
from collections.abc import Collection

from siamtrack.engine.tasks.base import Batch, NonFiniteLossError, Task, check_finite

__all__ = ["Batch", "NonFiniteLossError", "Task", "check_finite", "task_classes", "task_head_type"]


def task_classes(modules: Collection[str] | None = None) -> dict[str, type[Task]]:
    """Every :class:`Task` class defined so far, by ``<module>.<qualified name>``.

    This package's modules are imported first (a fixed list: its files), all of them or only those
    in ``modules``; a plugin's tasks are there once the plugin is loaded. Nothing is imported by a
    name given here.

    Args:
        modules: Import only these of this package's modules (others named are ignored); ``None``:
            every one. The SiamFC families' paths never import :mod:`~siamtrack.engine.tasks.rpn`,
            which needs torchvision.
    """
    for module in pkgutil.iter_modules(__path__):
        name = f"{__name__}.{module.name}"
        if modules is None or name in modules:
            importlib.import_module(name)
    found: dict[str, type[Task]] = {}
    todo = [Task]
    while todo:
        cls = todo.pop()
        found[f"{cls.__module__}.{cls.__qualname__}"] = cls
        todo += cls.__subclasses__()
    return found


def task_head_type(target: str) -> str | None:
    """The ``head_type`` of the task class a stored ``model.task._target_`` names exactly, or ``None``.

    For data read from a checkpoint: the name is only compared with :func:`task_classes`, never
    imported; of this package's own modules only the one the name starts with is loaded.
    """
    if not isinstance(target, str):
        return None
    prefixes = {target.rsplit(".", depth)[0] for depth in range(1, target.count(".") + 1)}
    cls = task_classes(prefixes).get(target)
    return cls.head_type or None if cls is not None else None
