"""Optional tracker methods a controller can use beyond ``init`` / ``update``.

A plain :class:`~siamtrack.runtime.registry.Tracker` only follows its own
estimate. :class:`~siamtrack.runtime.multi.MultiTargetController` does more
with trackers that also offer:

* ``set_search_center(center, size=None)`` (:class:`Steerable`): search
  around ``center`` ``(cx, cy)`` (and at ``size`` ``(w, h)``) at the next
  ``update``, e.g. a Kalman prediction, or several probe positions while the
  target is lost. Every :class:`~siamtrack.runtime.siamese.SiameseTracker`
  (score map, SiamRPN) implements it, and the next protocol too;
* ``update_template(frame, box, rate)`` (:class:`TemplateUpdatable`): blend
  the appearance in ``box`` into the template with weight ``rate`` (the
  controller calls it only while the target is confidently tracked). Trackers
  without it are re-initialised on the box instead, when appearance updates
  are enabled.

Also here: the small helpers those implementations use.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from siamtrack.runtime.bundle import BundleError

__all__ = ["Steerable", "TemplateUpdatable", "as_pair", "blend_template_outputs", "check_rate"]


@runtime_checkable
class Steerable(Protocol):
    """A tracker whose next search region can be placed from outside."""

    def set_search_center(self, center, size=None) -> None:
        """Search around ``center`` ``(cx, cy)`` (at ``size`` ``(w, h)`` if given) at the next update."""
        ...


@runtime_checkable
class TemplateUpdatable(Protocol):
    """A tracker whose template can be refreshed online."""

    def update_template(self, frame: np.ndarray, box, rate: float = 1.0) -> None:
        """Blend the appearance of ``box`` in ``frame`` into the template with weight ``rate``."""
        ...


def as_pair(values, what: str, positive: bool = False) -> np.ndarray:
    """``(a, b)`` → ``[2]`` float64.

    Raises:
        ValueError: (naming ``what``) unless two finite numbers, positive if ``positive``.
    """
    arr = np.asarray(values, dtype=np.float64).reshape(-1)
    if arr.shape != (2,) or not np.all(np.isfinite(arr)) or (positive and np.any(arr <= 0)):
        need = "2 positive finite numbers" if positive else "2 finite numbers"
        raise ValueError(f"{what} must be {need}, got {np.asarray(values).tolist()!r}")
    return arr


def check_rate(rate: float) -> float:
    """``rate`` as a float in ``[0, 1]``, else ValueError."""
    rate = float(rate)
    if not 0.0 <= rate <= 1.0:
        raise ValueError(f"template update rate must lie in [0, 1], got {rate}")
    return rate


def blend_template_outputs(old: dict[str, np.ndarray], new: dict[str, np.ndarray],
                           rate: float) -> dict[str, np.ndarray]:
    """``(1 − rate) · old + rate · new`` per template output.

    Args:
        old: Current template outputs by name.
        new: Outputs for the new appearance (same names and shapes).
        rate: Weight of ``new`` in ``[0, 1]``.

    Returns:
        New dict; each array keeps ``old``'s dtype.

    Raises:
        BundleError: if the names or shapes differ (a backend that changed between calls).
    """
    if set(old) != set(new) or any(old[k].shape != new[k].shape for k in old):
        raise BundleError(f"template outputs changed between calls: "
                          f"{ {k: v.shape for k, v in old.items()} } vs { {k: v.shape for k, v in new.items()} }")
    return {k: ((1.0 - rate) * old[k] + rate * new[k]).astype(old[k].dtype) for k in old}

