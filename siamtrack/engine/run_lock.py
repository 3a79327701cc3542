"""One training process per run folder: a lock file with the holder's pid.

Two runs started with the same ``run_name`` would otherwise write the same
``checkpoints/step_*.pt`` names in turn and both end "successfully" with one
run's weights. :func:`acquire_run_lock` takes ``<run_dir>/run.lock``:

* the file holds the holder's pid, host, start time and command line; the
  lock itself is an exclusive ``flock`` on it, which the kernel drops when
  the holder dies however it dies (SIGKILL included), so a lock left by a dead
  process is never mistaken for a live one and is taken over with a note;
* a second live process fails at once with :class:`RunLockError` naming the
  holder and what to do;
* within one process the lock is re-entrant (the CLI takes it before building
  the trainer, :meth:`~siamtrack.engine.trainer.Trainer.fit` takes it again);
* it is released (file removed) by :func:`release_run_lock` or at exit;
* ``run.lock`` must be a regular file: it is opened with ``O_NOFOLLOW``, so a
  symbolic link planted under that name is refused instead of followed (the
  lock's truncate-and-write would otherwise overwrite whatever it points at).

On a platform without ``fcntl`` the pid in the file is checked instead
(``os.kill(pid, 0)``), which cannot tell a reused pid from the holder.
"""

from __future__ import annotations

import atexit
import json
import logging
import os
import socket
import stat
import sys
import time
from pathlib import Path
from typing import IO

try:
    import fcntl
except ImportError:  # pragma: no cover - not on Linux/macOS
    fcntl = None

__all__ = ["LOCK_FILE", "RunLockError", "acquire_run_lock", "release_run_lock", "lock_holder",
           "check_run_folder_free", "remove_stale_temporaries"]

log = logging.getLogger(__name__)

#: Name of the lock file inside a run folder.
LOCK_FILE = "run.lock"

# Resolved run folder -> open lock file of this process (the flock lives as long as it is open).
_HELD: dict[Path, IO[str]] = {}


class RunLockError(RuntimeError):
    """Another live process holds the run folder."""


#: ``open(2)`` flags of the lock file: read-write, created if missing, never through a symbolic link.
_OPEN_FLAGS = os.O_RDWR | os.O_CREAT | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_CLOEXEC", 0)


def _open_lock_file(path: Path) -> IO[str]:
    """``path`` opened for reading and writing without following a symbolic link.

    Raises:
        RunLockError: if ``path`` is a symbolic link, or anything but a regular file, or cannot be opened.
    """
    try:
        fd = os.open(path, _OPEN_FLAGS, 0o644)
    except OSError as exc:
        kind = "a symbolic link" if path.is_symlink() else f"not openable ({exc.strerror})"
        raise RunLockError(f"lock file {path} is {kind}; siamtrack-train writes its own regular file there: "
                           f"remove {path} (nothing else in the run folder needs to change)") from exc
    if not stat.S_ISREG(os.fstat(fd).st_mode):
        os.close(fd)
        raise RunLockError(f"lock file {path} is not a regular file; remove it and start the run again")
    return os.fdopen(fd, "r+")


def _read(path: Path) -> dict:
    try:
        info = json.loads(path.read_text())
        return info if isinstance(info, dict) else {}
    except (OSError, ValueError):
        return {}


def _holder_text(info: dict) -> str:
    started = info.get("started")
    when = time.strftime("%Y-%m-%d %H:%M:%S", time.localtime(started)) if isinstance(started, (int, float)) else "?"
    return f"pid {info.get('pid', '?')} on {info.get('host', '?')} (started {when}: {info.get('command', '?')})"


def _pid_alive(pid) -> bool:
    if not isinstance(pid, int) or pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # exists, owned by someone else
        return True
    return True


def lock_holder(run_dir: str | Path) -> dict | None:
    """Who holds ``run_dir`` now: the lock file's content, or ``None`` when no live process does."""
    path = Path(run_dir) / LOCK_FILE
    if not path.is_file():
        return None
    if fcntl is None:
        info = _read(path)
        return info if _pid_alive(info.get("pid")) else None
    try:
        handle = open(path)
    except FileNotFoundError:  # released meanwhile
        return None
    with handle:
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            return _read(path) or {"pid": "?"}
        fcntl.flock(handle, fcntl.LOCK_UN)
    return None


def _busy(run_dir: Path, info: dict) -> RunLockError:
    return RunLockError(f"run folder {run_dir} is in use by {_holder_text(info)}; give this run another "
                        f"run_name=... (or hydra.run.dir=...), or wait until that run ends (or stop it; its "
                        f"newest checkpoint resumes with trainer.resume=auto)")


def _try_flock(handle: IO[str], attempts: int = 5, pause_s: float = 0.05) -> bool:
    """Exclusive non-blocking flock, retried briefly: a :func:`lock_holder` peek holds it for microseconds."""
    for attempt in range(attempts):
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
            return True
        except BlockingIOError:
            if attempt + 1 < attempts:
                time.sleep(pause_s)
    return False


def check_run_folder_free(run_dir: str | Path) -> None:
    """Raise :class:`RunLockError` (naming the holder) if another live process holds ``run_dir``; take nothing."""
    holder = lock_holder(run_dir)
    if holder is not None and holder.get("pid") != os.getpid():
        raise _busy(Path(run_dir), holder)


def acquire_run_lock(run_dir: str | Path) -> bool:
    """Take ``<run_dir>/run.lock`` for this process.

    Returns:
        ``True`` if this call took the lock, ``False`` if this process already held it.

    Raises:
        RunLockError: if another live process holds it (its pid, host, start
            time and command line are named).
    """
    run_dir = Path(run_dir)
    key = run_dir.resolve()
    if key in _HELD:
        return False
    run_dir.mkdir(parents=True, exist_ok=True)
    path = run_dir / LOCK_FILE
    me = {"pid": os.getpid(), "host": socket.gethostname(), "started": time.time(),
          "command": " ".join(sys.argv)[:300]}
    while True:
        handle = _open_lock_file(path)
        if fcntl is not None:
            if not _try_flock(handle):
                info = _read(path)
                handle.close()
                raise _busy(run_dir, info)
            # The previous holder may have removed the file between our open and our flock:
            # then we locked an orphan inode and must start again on the new file (lstat: a
            # symbolic link put in its place is another inode, and the next open refuses it).
            try:
                same = os.lstat(path).st_ino == os.fstat(handle.fileno()).st_ino
            except FileNotFoundError:
                same = False
            if not same:
                handle.close()
                continue
        previous = _read(path)
        if previous.get("pid") not in (None, os.getpid()):
            if fcntl is None and _pid_alive(previous.get("pid")):
                handle.close()
                raise _busy(run_dir, previous)
            log.warning(f"taking over the stale lock {path} of {_holder_text(previous)}, which is no longer "
                        "running")
        handle.seek(0)
        handle.truncate()
        handle.write(json.dumps(me) + "\n")
        handle.flush()
        _HELD[key] = handle
        return True


def release_run_lock(run_dir: str | Path) -> None:
    """Give up this process's lock on ``run_dir`` (no-op if it holds none) and remove the file."""
    handle = _HELD.pop(Path(run_dir).resolve(), None)
    if handle is None:
        return
    path = Path(run_dir) / LOCK_FILE
    try:
        # Remove while still holding it: a waiter then re-checks the inode and retries on a fresh file.
        if _read(path).get("pid") == os.getpid():
            path.unlink(missing_ok=True)
    finally:
        handle.close()


@atexit.register
def _release_all() -> None:
    for run_dir in list(_HELD):
        release_run_lock(run_dir)


def remove_stale_temporaries(folder: str | Path, pattern: str = "*.tmp") -> int:
    """Delete leftovers of killed atomic writes (``step_*.pt*.tmp``) in ``folder``.

    Only call while holding the run's lock: a live writer's temporary would go too.

    Returns:
        How many files were removed.
    """
    folder = Path(folder)
    if not folder.is_dir():
        return 0
    removed = 0
    for path in folder.glob(pattern):
        if path.is_file():
            path.unlink(missing_ok=True)
            removed += 1
    return removed
