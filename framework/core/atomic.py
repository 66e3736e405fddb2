"""Atomic file writes (a temporary file in the same directory, fsync, then a rename) and the
checks of output paths that every command makes before any work.

An output file must be a regular file or absent, under a directory linkbench can write; an
existing one is replaced only when asked (``--force``), and never when it is a directory, a
device, a FIFO or a socket. An output directory must be a directory or absent. The outputs of
one command must be distinct paths (compared resolved), so that no output replaces another.
"""

from __future__ import annotations

import os
import stat
import tempfile
from collections.abc import Mapping
from pathlib import Path
from typing import BinaryIO, Callable

from framework.core.errors import ConfigError, LinkbenchError

_KINDS = ((stat.S_ISDIR, "a directory"), (stat.S_ISCHR, "a character device"),
          (stat.S_ISBLK, "a block device"), (stat.S_ISFIFO, "a FIFO"),
          (stat.S_ISSOCK, "a socket"))


class OutputExistsError(LinkbenchError, FileExistsError):
    """An output file exists and overwriting was not asked for, or it is not a regular file."""


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _kind(mode: int) -> str:
    return next((name for test, name in _KINDS if test(mode)), "not a regular file")


def _existing(path: Path) -> tuple[Path, os.stat_result]:
    """The path itself, or its nearest ancestor, that exists, with its stat (links followed)."""
    for candidate in (path, *path.parents):
        try:
            return candidate, os.stat(candidate)
        except (FileNotFoundError, NotADirectoryError):
            continue  # absent, or below a file: an ancestor says which
    return Path(path.anchor or "."), os.stat(path.anchor or ".")


def write_file(path: str | Path, write: Callable[[BinaryIO], None]) -> Path:
    """Writes ``path`` through ``write(binary stream)`` so that readers never see a partial
    file; the file gets the permissions an ordinary ``open`` would give it (mkstemp's are 0600).

    Raises:
        OutputExistsError: ``path`` exists and is not a regular file (a rename would replace
            a device node or a FIFO with the new file).
    """
    path = Path(path)
    if path.exists() and not path.is_file():
        raise OutputExistsError(f"{path}: {_kind(os.stat(path).st_mode)}, not a regular file; "
                                "refusing to replace it")
    path.parent.mkdir(parents=True, exist_ok=True)
    handle, temporary = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(handle, "wb") as stream:
            write(stream)
            stream.flush()
            os.fsync(stream.fileno())
        os.chmod(temporary, 0o666 & ~_umask())
        os.replace(temporary, path)
    except BaseException:
        Path(temporary).unlink(missing_ok=True)
        raise
    return path


def _check_writable(path: Path, ancestor: Path, key: str, source: str) -> None:
    """Creates and removes a probe file in ``ancestor`` (the nearest existing directory of
    ``path``): permissions, read-only mounts and /proc all answer only to a real creation."""
    if not ancestor.is_dir():
        raise ConfigError(source, key, str(path), f"a path under a directory ({ancestor} is a "
                                                  "file)")
    try:
        handle, probe = tempfile.mkstemp(dir=ancestor, prefix=".linkbench-probe-")
    except OSError as error:
        raise ConfigError(source, key, str(path),
                          f"a path linkbench can create ({ancestor}: {error.strerror})") from None
    os.close(handle)
    os.unlink(probe)


def check_output_file(path: str | Path, key: str, force: bool = False,
                      source: str = "command line") -> Path:
    """Checks an output file before any work: a regular file (replaced only with ``force``)
    or a new path, under a directory that can be written.

    Raises:
        OutputExistsError: a regular file exists and ``force`` is False.
        ConfigError: naming ``key``: the path is a directory, device, FIFO or socket, lies
            below a file, or its directory cannot be written.
    """
    path = Path(path)
    found, status = _existing(path)
    if found == path:
        if not stat.S_ISREG(status.st_mode):
            raise ConfigError(source, key, f"{path} ({_kind(status.st_mode)})",
                              "a regular file or a path that does not exist yet")
        if not force:
            raise OutputExistsError(f"{path}: exists; pass --force to overwrite it")
        found, _ = _existing(path.parent)
    _check_writable(path, found, key, source)
    return path


def check_output_directory(path: str | Path, key: str, source: str = "command line") -> Path:
    """Checks an output directory before any work: a directory or a new path that can be
    created (whether an existing one may hold files is the caller's rule).

    Raises:
        ConfigError: naming ``key``: the path is a file, lies below one, or cannot be written.
    """
    path = Path(path)
    found, status = _existing(path)
    if found == path and not stat.S_ISDIR(status.st_mode):
        kind = "a file" if stat.S_ISREG(status.st_mode) else _kind(status.st_mode)
        raise ConfigError(source, key, f"{path} ({kind})",
                          "a directory or a path that does not exist yet")
    _check_writable(path, found, key, source)
    return path


def check_distinct(paths: Mapping[str, str | Path | None], source: str = "command line") -> None:
    """Refuses two outputs of one command at the same place (resolved paths: ``x.png`` and
    ``./x.png`` are one file), so that neither replaces the other.

    Args:
        paths: option -> path (None where the option is not given).
    Raises:
        ConfigError: naming both options.
    """
    seen: dict[Path, str] = {}
    for key, path in paths.items():
        if path is None:
            continue
        resolved = Path(path).resolve()
        if resolved in seen:
            raise ConfigError(source, f"{seen[resolved]} and {key}", str(path),
                              "a different path for each output")
        seen[resolved] = key


def check_outputs(files: Mapping[str, str | Path | None], force: bool = False,
                  directories: Mapping[str, str | Path | None] | None = None,
                  source: str = "command line") -> None:
    """Every output of a command, checked together before any work and any write: distinct,
    then each file (``check_output_file``) and each directory (``check_output_directory``).

    Raises:
        ConfigError, OutputExistsError: as those checks.
    """
    directories = directories or {}
    check_distinct({**files, **directories}, source)
    for key, path in files.items():
        if path is not None:
            check_output_file(path, key, force, source)
    for key, path in directories.items():
        if path is not None:
            check_output_directory(path, key, source)
