"""The one reader of every file linkbench reads back: run directories (``manifest.json``, point
files), pytest-benchmark JSON, ``linkbench animate`` results, quality CSVs and the reference
cache.

A file read back may have been edited, truncated, replaced or planted. Every refusal is one
``ResultsError`` line naming the file (and, for a JSON value, the key):

- regular files only: a FIFO, a socket or a device (``/dev/zero``) is refused without reading
  (a FIFO is opened non-blocking, so it never hangs the reader);
- inside a ``root`` (a run directory, a results directory), no symlink that leads out of it;
- at most ``limit`` bytes (the file is never read past it), UTF-8 text;
- JSON nested at most MAX_DEPTH deep, with at most MAX_VALUES values and integers of at most
  MAX_DIGITS digits (a 5000-digit integer, or 100000 nested lists, is one line, never a
  ``ValueError`` or ``RecursionError``).
"""

from __future__ import annotations

import json
import os
import stat
from pathlib import Path
from typing import Any, BinaryIO

from framework.core.errors import ResultsError

MAX_BYTES = 32 * 2 ** 20
MAX_DEPTH = 64
MAX_VALUES = 4_000_000
MAX_DIGITS = 40
_KINDS = ((stat.S_ISDIR, "a directory"), (stat.S_ISCHR, "a character device"),
          (stat.S_ISBLK, "a block device"), (stat.S_ISFIFO, "a FIFO"),
          (stat.S_ISSOCK, "a socket"), (stat.S_ISLNK, "a symlink"))


def kind_of(mode: int) -> str:
    """What a stat mode is, in words (``a FIFO``); ``a regular file`` for one."""
    if stat.S_ISREG(mode):
        return "a regular file"
    return next((name for test, name in _KINDS if test(mode)), "not a regular file")


def check_inside(path: Path, root: Path, what: str) -> None:
    """Refuses ``path`` when, links followed, it leads out of ``root`` (a planted symlink).

    Raises:
        ResultsError: naming the path and where it leads.
    """
    real, base = os.path.realpath(path), os.path.realpath(root)
    if real != base and not real.startswith(base.rstrip(os.sep) + os.sep):
        raise ResultsError(f"{path}: a symlink out of {root} (to {real}); expected the {what} "
                           "itself, inside the directory")


def read_bytes(path: str | Path, what: str, root: str | Path | None = None,
               limit: int | None = None) -> bytes:
    """The bytes of a regular file of at most ``limit`` bytes.

    Args:
        what: what the file should be, for errors (``point file``).
        root: the directory the file belongs to; a symlink out of it is refused.
        limit: the largest size read (default MAX_BYTES).
    Raises:
        FileNotFoundError: there is no such file (callers say what was expected).
        ResultsError: not a regular file, a symlink out of ``root``, too large or unreadable.
    """
    path, limit = Path(path), MAX_BYTES if limit is None else limit
    if root is not None:
        check_inside(path, Path(root), what)
    try:
        handle = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_NOCTTY | os.O_CLOEXEC)
    except FileNotFoundError:
        raise
    except (OSError, ValueError) as error:  # ValueError: a NUL byte in the path
        raise ResultsError(f"{path}: unreadable {what} ({error})") from None
    try:
        status = os.fstat(handle)
        if not stat.S_ISREG(status.st_mode):
            raise ResultsError(f"{path}: {kind_of(status.st_mode)}, expected the {what} as a "
                               "regular file")
        if status.st_size > limit:
            raise ResultsError(f"{path}: {status.st_size} bytes, expected a {what} of at most "
                               f"{limit} bytes")
        data = _read_at_most(handle, limit + 1)
    except OSError as error:
        raise ResultsError(f"{path}: unreadable {what} ({error.strerror})") from None
    finally:
        os.close(handle)
    if len(data) > limit:  # it grew while being read
        raise ResultsError(f"{path}: more than {limit} bytes, expected a {what} of at most "
                           f"{limit} bytes")
    return data


def open_regular(path: str | Path, what: str, limit: int | None = None) -> BinaryIO:
    """A binary stream of a regular file of at most ``limit`` bytes (default MAX_BYTES), for
    readers that take a stream (``np.load``); the caller closes it.

    Raises:
        FileNotFoundError: there is no such file.
        ResultsError: not a regular file, too large or unreadable.
    """
    path, limit = Path(path), MAX_BYTES if limit is None else limit
    try:
        handle = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_NOCTTY | os.O_CLOEXEC)
    except FileNotFoundError:
        raise
    except (OSError, ValueError) as error:
        raise ResultsError(f"{path}: unreadable {what} ({error})") from None
    status = os.fstat(handle)
    if not stat.S_ISREG(status.st_mode) or status.st_size > limit:
        os.close(handle)
        found = kind_of(status.st_mode) if not stat.S_ISREG(status.st_mode) \
            else f"{status.st_size} bytes"
        raise ResultsError(f"{path}: {found}, expected a {what}: a regular file of at most "
                           f"{limit} bytes")
    return os.fdopen(handle, "rb")


def _read_at_most(handle: int, count: int) -> bytes:
    chunks, left = [], count
    while left > 0:
        chunk = os.read(handle, min(left, 2 ** 20))
        if not chunk:
            break
        chunks.append(chunk)
        left -= len(chunk)
    return b"".join(chunks)


def read_text(path: str | Path, what: str, root: str | Path | None = None,
              limit: int | None = None) -> str:
    """``read_bytes`` decoded as UTF-8.

    Raises:
        FileNotFoundError, ResultsError: as ``read_bytes``; not UTF-8 (naming the byte offset).
    """
    data = read_bytes(path, what, root, limit)
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as error:
        raise ResultsError(f"{path}: unreadable {what} (UnicodeDecodeError: byte {error.start} "
                           f"is {data[error.start:error.start + 4]!r}, expected UTF-8)") from None


def _parse_int(text: str) -> int:
    if len(text.lstrip("-")) > MAX_DIGITS:
        raise _TooLong(f"an integer of {len(text)} digits, expected at most {MAX_DIGITS}")
    return int(text)


class _TooLong(ValueError):
    """An integer longer than MAX_DIGITS digits."""


def parse_json(text: str, source: str | Path, what: str) -> Any:
    """One JSON document, with the bounds of this module.

    Raises:
        ResultsError: not JSON, too deep, too many values or too long an integer.
    """
    try:
        document = json.loads(text, parse_int=_parse_int)
    except _TooLong as error:
        raise ResultsError(f"{source}: unreadable {what} ({error})") from None
    except RecursionError:
        raise ResultsError(f"{source}: unreadable {what} (nesting deeper than {MAX_DEPTH}, "
                           f"expected at most {MAX_DEPTH} levels)") from None
    except ValueError as error:  # JSONDecodeError is one
        raise ResultsError(f"{source}: unreadable {what} ({type(error).__name__}: "
                           f"{str(error).splitlines()[0][:120]})") from None
    check_bounds(document, source, what)
    return document


def check_bounds(document: Any, source: str | Path, what: str) -> None:
    """Refuses a document nested deeper than MAX_DEPTH or of more than MAX_VALUES values
    (walked without recursion)."""
    stack, values = [(document, 1)], 0
    while stack:
        value, depth = stack.pop()
        values += 1
        if depth > MAX_DEPTH:
            raise ResultsError(f"{source}: unreadable {what} (nesting deeper than {MAX_DEPTH}, "
                               f"expected at most {MAX_DEPTH} levels)")
        if values > MAX_VALUES:
            raise ResultsError(f"{source}: unreadable {what} (more than {MAX_VALUES} values)")
        if isinstance(value, dict):
            stack.extend((item, depth + 1) for item in value.values())
        elif isinstance(value, list):
            stack.extend((item, depth + 1) for item in value)


def load_json(path: str | Path, what: str, root: str | Path | None = None,
              limit: int | None = None) -> Any:
    """The JSON document of a regular file (``read_text`` then ``parse_json``).

    Raises:
        FileNotFoundError: there is no such file.
        ResultsError: see ``read_bytes`` and ``parse_json``.
    """
    return parse_json(read_text(path, what, root, limit), path, what)
