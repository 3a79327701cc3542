"""Write a bundle beside its destination and publish it in one atomic step, once every check has passed.

A bundle is several files that must agree (``bundle.json`` holds the graphs'
hashes), so replacing them one by one leaves a moment where the folder holds
neither the old bundle nor the new one: a ``SIGKILL`` there (an out-of-memory
kill, a cluster pre-emption) left two ``.onnx`` files and no ``bundle.json``.
:func:`staged_bundle` therefore builds the whole new folder as a sibling and
exchanges the two folders with one ``renameat2(RENAME_EXCHANGE)`` system call
(Linux; ext4, xfs, btrfs, tmpfs ...): at every moment ``output`` is the old
bundle or the new one, complete. Files of ``output`` that the new bundle does
not write are carried into the new folder (hard links), so they stay where
they were.

Where the exchange is not available (another OS, a file system without it),
the old folder is renamed aside to ``.<name>.previous-*`` and the new one
renamed into place; a kill between those two renames leaves ``output``
missing and the previous bundle complete in that sibling, which the next
export of ``output`` moves back first (and the runtime names in its error).

Staging folders ``.<name>.export-*`` are held by their export (an ``flock`` on
the ``.lock`` file beside each); the ones a killed export left are removed,
with a note, by the next export into the same ``output``.
"""

from __future__ import annotations

import contextlib
import ctypes
import errno
import logging
import os
import shutil
import stat
import tempfile
from pathlib import Path
from typing import IO, Iterator

try:
    import fcntl
except ImportError:  # pragma: no cover - not on Linux/macOS
    fcntl = None

from siamtrack.runtime.bundle import PREVIOUS_MARK

__all__ = ["staged_bundle", "PREVIOUS_MARK", "STAGING_MARK"]

log = logging.getLogger(__name__)

#: ``.<name><STAGING_MARK>XXXX``: a folder an export writes into (``.<name><PREVIOUS_MARK>XXXX``: a bundle
#: moved aside by the fallback publish).
STAGING_MARK = ".export-"

#: Suffix of the file beside a staging folder that its export holds an ``flock`` on while it runs.
_HOLD_SUFFIX = ".lock"

_RENAME_EXCHANGE = 2  # linux/fs.h
_AT_FDCWD = -100
_UNSUPPORTED = (errno.EINVAL, errno.ENOSYS, errno.ENOTSUP, errno.EXDEV)


def _exchange(a: Path, b: Path) -> bool:
    """Swap the directory entries ``a`` and ``b`` atomically; ``False`` if this system cannot.

    Raises:
        OSError: for any other failure (permissions, a missing path).
    """
    renameat2 = getattr(ctypes.CDLL(None, use_errno=True), "renameat2", None)
    if renameat2 is None:
        return False
    renameat2.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    if renameat2(_AT_FDCWD, os.fsencode(a), _AT_FDCWD, os.fsencode(b), _RENAME_EXCHANGE) == 0:
        return True
    code = ctypes.get_errno()
    if code in _UNSUPPORTED:
        return False
    raise OSError(code, f"cannot exchange {a} and {b}: {os.strerror(code)}")


def _new_stage(output: Path) -> tuple[Path, IO[bytes]]:
    """A fresh staging folder for ``output`` and the open, ``flock``-ed hold file beside it.

    The hold file is made (and locked) before the folder, so a staging folder
    without a locked hold file belongs to no running export.
    """
    fd, hold_path = tempfile.mkstemp(prefix=f".{output.name}{STAGING_MARK}", suffix=_HOLD_SUFFIX,
                                     dir=output.parent)
    hold = os.fdopen(fd, "wb")
    if fcntl is not None:
        fcntl.flock(hold, fcntl.LOCK_EX | fcntl.LOCK_NB)  # a fresh file: nobody else holds it
    stage = Path(hold_path[:-len(_HOLD_SUFFIX)])
    os.mkdir(stage, 0o700)
    return stage, hold


def _abandoned(folder: Path) -> bool:
    """Whether a staging folder's export is gone: its hold file is missing or nobody holds it."""
    if fcntl is None:
        return False  # cannot tell a running export from a dead one: leave it
    try:
        handle = open(f"{folder}{_HOLD_SUFFIX}", "rb")
    except FileNotFoundError:
        return True
    except OSError:
        return False
    with handle:
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            return False
    return True


def _remove(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path, ignore_errors=True)
    else:
        path.unlink(missing_ok=True)


def _recover(output: Path) -> None:
    """Undo what killed exports of ``output`` left: a bundle moved aside, abandoned staging folders."""
    parent, name = output.parent, output.name
    previous = sorted(p for p in parent.glob(f".{name}{PREVIOUS_MARK}*") if p.is_dir())
    if previous and not output.exists():
        os.rename(previous[0], output)
        log.warning(f"an interrupted export had moved the bundle {output} aside to {previous[0].name}; "
                    "moved it back")
        previous = previous[1:]
    stale = [p for p in parent.glob(f".{name}{STAGING_MARK}*") if p.is_dir() and _abandoned(p)] + previous
    for path in stale:
        _remove(path)
        Path(f"{path}{_HOLD_SUFFIX}").unlink(missing_ok=True)
    for hold in parent.glob(f".{name}{STAGING_MARK}*{_HOLD_SUFFIX}"):  # killed after its folder went
        folder = Path(str(hold)[:-len(_HOLD_SUFFIX)])
        if not folder.exists() and _abandoned(folder):
            hold.unlink(missing_ok=True)
    if stale:
        log.warning(f"removed {len(stale)} staging folder(s) left in {parent} by interrupted exports of "
                    f"{name} ({', '.join(p.name for p in stale)})")


def _carry_over(output: Path, stage: Path) -> None:
    """Hard-link (else copy) every entry of ``output`` that the new bundle does not write into ``stage``."""
    for entry in output.iterdir():
        target = stage / entry.name
        if target.exists() or target.is_symlink():
            continue  # written by the export: the new version replaces it
        if entry.is_symlink():
            os.symlink(os.readlink(entry), target)
        elif entry.is_dir():
            shutil.copytree(entry, target, symlinks=True, copy_function=_link_or_copy)
        else:
            _link_or_copy(entry, target)


def _link_or_copy(src: str | Path, dst: str | Path) -> None:
    try:
        os.link(src, dst)
    except OSError:
        shutil.copy2(src, dst)


def _folder_mode(output: Path) -> int:
    """The permission bits the published folder gets: those of ``output``, else what ``mkdir`` would give."""
    if output.is_dir():
        return stat.S_IMODE(output.stat().st_mode)
    umask = os.umask(0o022)  # the umask can only be read by setting it; put it straight back
    os.umask(umask)
    return 0o777 & ~umask


def _publish(stage: Path, output: Path) -> None:
    """Make ``stage`` the folder ``output`` in one atomic step (module docstring); ``stage`` is gone afterwards."""
    os.chmod(stage, _folder_mode(output))  # mkdtemp made it private (0700)
    if not output.exists():
        os.rename(stage, output)
        return
    _carry_over(output, stage)
    if _exchange(stage, output):
        shutil.rmtree(stage, ignore_errors=True)  # now the previous bundle
        return
    aside = output.parent / f".{output.name}{PREVIOUS_MARK}{stage.name.rsplit(STAGING_MARK, 1)[-1]}"
    os.rename(output, aside)
    os.rename(stage, output)  # a kill just before this leaves the previous bundle in aside, for _recover
    shutil.rmtree(aside, ignore_errors=True)


@contextlib.contextmanager
def staged_bundle(output: str | Path) -> Iterator[Path]:
    """A temporary sibling folder of ``output`` to export into, published atomically only on success.

    Inside the ``with`` block everything (graphs, parity check, quantization)
    happens in a fresh folder ``<parent>/.<name>.export-XXXX`` on the same
    file system. If the block raises, that folder is deleted and ``output``
    is left exactly as it was, so an existing bundle there survives any
    failed export byte for byte. If it succeeds, the staging folder, with the
    files of ``output`` it does not replace carried over, takes the place of
    ``output`` in one step (module docstring), so a ``SIGKILL`` at any moment
    leaves the old bundle or the new one, complete. Staging folders left by
    killed exports of ``output`` are removed first, with a note.

    Args:
        output: Destination bundle folder (created if missing; a symbolic link to
            a folder is followed, so the link keeps pointing at the bundle).

    Yields:
        The staging folder.

    Raises:
        ValueError: if ``output`` exists and is not a folder.
    """
    output = Path(output)
    if output.is_symlink():
        output = output.resolve()
    if output.exists() and not output.is_dir():
        raise ValueError(f"output {output} is a file, not a bundle folder; give output= a folder (created if "
                         "missing)")
    output.parent.mkdir(parents=True, exist_ok=True)
    _recover(output)
    stage, hold = _new_stage(output)
    try:
        yield stage
        _publish(stage, output)
    finally:
        shutil.rmtree(stage, ignore_errors=True)
        Path(f"{stage}{_HOLD_SUFFIX}").unlink(missing_ok=True)
        hold.close()
