"""Checks for run settings: each failure is a :class:`ConfigError` naming the setting (``trainer.max_steps=...``)."""

from __future__ import annotations

import difflib
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import fields
from typing import Any

__all__ = ["ConfigError", "check_int", "check_number", "check_choice", "from_settings", "unknown_keys"]


class ConfigError(ValueError):
    """A run setting has the wrong type or range; the message names the setting."""


def _is_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def check_int(value: Any, name: str, minimum: int) -> int:
    """``value`` if it is an integer ``>= minimum``, else :class:`ConfigError` naming ``name``."""
    if not _is_int(value) or value < minimum:
        need = "a positive integer" if minimum == 1 else f"an integer >= {minimum}"
        raise ConfigError(f"{name}={value!r} must be {need}")
    return value


def check_number(value: Any, name: str, low: float | None = None, high: float | None = None,
                 low_open: bool = False) -> float:
    """``value`` as a float if it is a finite number in the range, else :class:`ConfigError` naming ``name``."""
    ok = _is_number(value) and (low is None or (value > low if low_open else value >= low)) \
        and (high is None or value <= high)
    if not ok:
        bounds = ("" if low is None else f" {'>' if low_open else '>='} {low}") + \
                 ("" if high is None else f"{' and' if low is not None else ''} <= {high}")
        raise ConfigError(f"{name}={value!r} must be a finite number{bounds}")
    return float(value)


def check_choice(value: Any, name: str, choices: Sequence[str]) -> str:
    """``value`` if it is one of ``choices``, else :class:`ConfigError` naming ``name``."""
    if value not in choices:
        raise ConfigError(f"{name}={value!r}; expected one of {tuple(choices)}")
    return value


def unknown_keys(paths: Sequence[str], valid: Iterable[str], what: str) -> ConfigError:
    """The error for config keys that do not exist, naming them, the likely intended one and the valid ones.

    Args:
        paths: Full dotted keys, e.g. ``["model.net.backbone.widht"]``.
        valid: The keys their node may have.
        what: What each would have to be, with its article (``"a trainer setting"``).

    Returns:
        e.g. ``model.net.backbone.widht: not an argument of ...AlexNet (did you mean
        model.net.backbone.width?); valid: width``.
    """
    valid = sorted(valid)
    hint = ""
    if len(paths) == 1:
        parent, _, key = paths[0].rpartition(".")
        close = difflib.get_close_matches(key, valid, n=1)
        hint = f" (did you mean {parent + '.' if parent else ''}{close[0]}?)" if close else ""
    return ConfigError(f"{', '.join(paths)}: not {what}{hint}; valid: {', '.join(valid)}")


def from_settings(cls, values: Mapping[str, Any], group: str):
    """``cls(**values)`` for a settings dataclass, refusing keys it does not have (named as ``group.key``)."""
    known = {f.name for f in fields(cls)}
    unknown = sorted(set(values) - known)
    if unknown:
        raise unknown_keys([f"{group}.{k}" for k in unknown], known, f"a {group} setting")
    return cls(**dict(values))
