"""The lock of a run directory: one writer at a time (a sweep, or a ``--resume`` of it).

The lock is an advisory ``flock`` on ``<run>/.lock``, which names its holder (process id,
host, start time, command) while it is held and is empty at rest. The kernel releases it when
the holder ends, however it ends (Ctrl-C, SIGKILL, a lost node), so a stale lock never blocks
a ``--resume``; a second writer while the first lives gets one line naming the holder. A
process that holds the lock of a directory may take it again (a run, then a resume in the same
process).
"""

from __future__ import annotations

import datetime as dt
import fcntl
import os
import platform
import sys
from pathlib import Path

from framework.core.errors import ResultsError

LOCK_NAME = ".lock"
_HELD: dict[tuple[int, int], int] = {}  # (device, inode) of a run directory -> lock descriptor


def _directory(path: Path) -> int:
    try:
        return os.open(path, os.O_RDONLY | os.O_DIRECTORY | os.O_NOFOLLOW | os.O_CLOEXEC)
    except OSError as error:
        raise ResultsError(f"{path}: not a run directory linkbench can lock ({error.strerror}; "
                           "a symlink is refused)") from None


def _holder(handle: int) -> str:
    os.lseek(handle, 0, os.SEEK_SET)
    text = os.read(handle, 1024).decode("utf-8", "replace").strip()
    return " ".join(text.split()) or "another process"


def lock(path: str | Path) -> None:
    """Takes the lock of the run directory ``path`` for this process (until ``release`` or
    the process's end).

    Raises:
        ResultsError: another process holds it (naming the holder), or the directory is a
            symlink or cannot be opened.
    """
    path = Path(path)
    directory = _directory(path)
    try:
        status = os.fstat(directory)
        key = (status.st_dev, status.st_ino)
        if key in _HELD:
            return
        handle = os.open(LOCK_NAME, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_CLOEXEC, 0o666,
                         dir_fd=directory)
    except OSError as error:
        raise ResultsError(f"{path / LOCK_NAME}: cannot be opened ({error.strerror}); expected "
                           "a lock file linkbench can create") from None
    finally:
        os.close(directory)
    try:
        fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        holder = _holder(handle)
        os.close(handle)
        raise ResultsError(f"{path}: in use by {holder}; wait for it to end, or choose another "
                           "--out") from None
    note = (f"pid {os.getpid()} on {platform.node()} since "
            f"{dt.datetime.now().isoformat(timespec='seconds')}: {' '.join(sys.argv)[:300]}\n")
    os.ftruncate(handle, 0)
    os.pwrite(handle, note.encode(), 0)
    _HELD[key] = handle


def release(path: str | Path) -> None:
    """Gives the lock of ``path`` back (nothing where this process does not hold it)."""
    try:
        status = os.stat(path, follow_symlinks=False)
    except OSError:
        return
    handle = _HELD.pop((status.st_dev, status.st_ino), None)
    if handle is not None:
        os.ftruncate(handle, 0)  # no holder: the file at rest is empty
        os.close(handle)
