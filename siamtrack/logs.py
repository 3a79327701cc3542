"""How siamtrack's log messages look: plain text on the console, time and level in log files.

siamtrack's modules report through :mod:`logging` (``log = logging.getLogger(__name__)``;
INFO for what a run did, WARNING for what the user should look at) and never
configure it. The Hydra apps do, through ``configs/hydra/job_logging/``
(``siamtrack``: console + ``<run dir>/<app>.log``; ``console``: console only);
a script that calls library code outside a Hydra app calls
:func:`log_to_console`. Torch-free, like the runtime apps that use it.
"""

from __future__ import annotations

import logging
import sys
from typing import TextIO

__all__ = ["ConsoleFormatter", "log_to_console"]


class ConsoleFormatter(logging.Formatter):
    """A message as its text alone; a warning or error prefixed with its level (``warning: ...``).

    The console then shows what the apps printed before they logged, while the
    log file's own formatter adds time, logger and level.
    """

    def format(self, record: logging.LogRecord) -> str:
        text = super().format(record)
        return f"{record.levelname.lower()}: {text}" if record.levelno >= logging.WARNING else text


def log_to_console(level: int = logging.INFO, stream: TextIO | None = None) -> None:
    """Show siamtrack's messages on the console in a script that runs library code outside a Hydra app.

    Args:
        level: Lowest level shown.
        stream: Where to (default ``sys.stdout``, as in the apps).

    Does nothing when the root logger already has a handler (an app or the
    caller configured logging first), as :func:`logging.basicConfig`.
    """
    handler = logging.StreamHandler(stream or sys.stdout)
    handler.setFormatter(ConsoleFormatter())
    logging.basicConfig(level=level, handlers=[handler])
