"""Shell completion for the sub-command apps (``siamtrack-bench``, ``siamtrack-data``), built on Hydra's.

Hydra's apps complete once ``eval "$(siamtrack-train -sc install=bash)"`` has run: the
shell function it installs calls ``<app> -sc query=<shell>`` with the command line in
``COMP_LINE`` and offers what that prints. A sub-command app reads one word before its
Hydra overrides (``siamtrack-bench runtime bundle=...``), which Hydra's query would take
for an override, so :func:`complete` answers the query itself: the command names for
the first word, then the command's own keys (``bundle=``, ``threads=``) and Hydra's own
completion of ``configs/train.yaml`` for the rest of the line. Installing and
uninstalling are Hydra's (same shells: bash, zsh through bash's script, fish).
"""

from __future__ import annotations

import os
import sys
from collections.abc import Callable, Iterable, Mapping

__all__ = ["COMPLETION_FLAGS", "complete", "is_completion"]

#: Hydra's shell-completion flag, short and long.
COMPLETION_FLAGS = ("-sc", "--shell-completion")


def _query_shell(argv: list[str]) -> str | None:
    """``bash`` for ``-sc query=bash`` (the shell asking for candidates); ``None`` for install/uninstall."""
    value = argv[1] if len(argv) > 1 else ""
    return value.partition("=")[2] or None if value.startswith("query=") else None


def _print(candidates: Iterable[str]) -> None:
    # One per line: bash's compgen -W splits on any white space, fish reads lines.
    for text in candidates:
        print(text)


def complete(argv: list[str], commands: Mapping[str, Iterable[str]], prog: str,
             run_hydra_train: Callable[[list[str]], None]) -> None:
    """Answer ``prog -sc ...``: install / uninstall through Hydra, or a query for the line in ``COMP_LINE``.

    Args:
        argv: The arguments after the program name, starting with a flag of :data:`COMPLETION_FLAGS`.
        commands: Command name → its own keys (completed as ``key=``).
        prog: The program name as typed (``siamtrack-bench``).
        run_hydra_train: Runs Hydra on ``configs/train.yaml`` with these arguments after the program
            name (Hydra answers ``-sc`` and exits before any task runs).
    """
    shell = _query_shell(argv)
    if shell is None:  # install / uninstall: Hydra's script for this program (it queries us back)
        run_hydra_train(argv)
        return
    line = os.environ.get("COMP_LINE", prog)
    words = line.split()
    new_word = line.endswith(" ")
    if len(words) < 2 or (len(words) == 2 and not new_word):  # the command itself
        typed = words[1] if len(words) == 2 else ""
        _print(sorted(name for name in commands if name.startswith(typed)))
        return
    command = words[1]
    if command not in commands:
        return  # nothing valid follows an unknown command
    own = set(commands[command])
    typed = "" if new_word else words[-1]
    _print(sorted(f"{key}=" for key in own if f"{key}=".startswith(typed)))
    # Hydra completes the rest as a line of train.yaml overrides: the command and its own
    # key=value words (not train.yaml's) are left out, the word being typed is kept.
    done = words[2:] if new_word else words[2:-1]
    rest = [w for w in done if w.partition("=")[0] not in own] + ([] if new_word else [typed])
    os.environ["COMP_LINE"] = " ".join([prog, *rest]) + (" " if new_word else "")
    sys.stdout.flush()
    run_hydra_train([argv[0], f"query={shell}"])


def is_completion(argv: list[str]) -> bool:
    """Whether ``argv`` (after the program name) asks for shell completion."""
    return bool(argv) and argv[0] in COMPLETION_FLAGS
