"""Atomic file writes (a temporary file in the same directory, fsync, then a rename) and the
checks of output paths that every command makes before any work.

An output file must be a regular file or absent, under a directory linkbench can write; an
existing one is replaced only when asked (``--force``), and never when it is a directory, a
device, a FIFO or a socket. An output directory must be a directory or absent. The outputs of
one command must be distinct paths (compared resolved), so that no output replaces another.
"""

from __future__ import annotations

import errno
import os
import secrets
import stat
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import BinaryIO, Callable

from framework.core.errors import ConfigError, LinkbenchError

_KINDS = ((stat.S_ISDIR, "a directory"), (stat.S_ISCHR, "a character device"),
          (stat.S_ISBLK, "a block device"), (stat.S_ISFIFO, "a FIFO"),
          (stat.S_ISSOCK, "a socket"))


class OutputExistsError(LinkbenchError, FileExistsError):
    """An output file exists and overwriting was not asked for, or it is not a regular file."""


def _kind(mode: int) -> str:
    return next((name for test, name in _KINDS if test(mode)), "not a regular file")


def _existing(path: Path) -> tuple[Path, os.stat_result]:
    """The path itself, or its nearest ancestor, that exists, with its stat (links followed)."""
    for candidate in (path, *path.parents):
        try:
            return candidate, os.stat(candidate)
        except (FileNotFoundError, NotADirectoryError):
            continue  # absent, or below a file: an ancestor says which
        except OSError as error:
            if error.errno != errno.ENAMETOOLONG:
                raise
            continue  # a name too long to exist: the probe of its directory says so
    return Path(path.anchor or "."), os.stat(path.anchor or ".")


class OutputWriteError(LinkbenchError, OSError):
    """An output could not be written (a full disk, a planted symlink, a lost directory)."""


MIN_FREE_BYTES = 16 * 2 ** 20  # below this a run or a report would fail part-way
_TEMPORARY_STEM = 24  # characters of the final name kept in its temporary's name


def temporary_name(name: str) -> str:
    """The name of the temporary file beside ``name``: hidden, at most _TEMPORARY_STEM
    characters of the name and a random part (so it is never longer than a short name)."""
    return f".{name[:_TEMPORARY_STEM]}.{secrets.token_hex(4)}.tmp"


def _open_directory(root: Path, parts: tuple[str, ...]) -> int:
    """A descriptor of ``root / parts``: ``root`` opened without following a final symlink,
    each part below created where absent and never followed as a symlink.

    Raises:
        OSError: a part is a symlink (ELOOP, ENOTDIR) or cannot be created.
    """
    handle = os.open(root, os.O_RDONLY | os.O_DIRECTORY | os.O_NOFOLLOW | os.O_CLOEXEC)
    try:
        for part in parts:
            try:
                os.mkdir(part, 0o777, dir_fd=handle)
            except FileExistsError:
                pass
            inner = os.open(part, os.O_RDONLY | os.O_DIRECTORY | os.O_NOFOLLOW | os.O_CLOEXEC,
                            dir_fd=handle)
            os.close(handle)
            handle = inner
    except BaseException:
        os.close(handle)
        raise
    return handle


def make_directory(root: str | Path, relative: str) -> None:
    """Creates ``root / relative`` (each part below ``root`` never followed as a symlink).

    Raises:
        OutputWriteError: a part is a symlink or cannot be created.
    """
    try:
        os.close(_open_directory(Path(root), Path(relative).parts))
    except OSError as error:
        raise OutputWriteError(f"{Path(root) / relative}: not created ({error.strerror}; a "
                               "symlink in the way is refused)") from None


def _below(path: Path, root: Path | None) -> tuple[Path, tuple[str, ...]]:
    """(the directory opened first, the parts from it to ``path``'s directory)."""
    if root is None:
        path.parent.mkdir(parents=True, exist_ok=True)
        return path.parent, ()
    relative = path.parent.relative_to(root)
    if ".." in relative.parts:
        raise ValueError(f"{path} is not inside {root}")
    return root, relative.parts


def write_file(path: str | Path, write: Callable[[BinaryIO], None], overwrite: bool = True,
               root: str | Path | None = None) -> Path:
    """Writes ``path`` through ``write(binary stream)`` so that readers never see a partial
    file: a temporary file created beside it (never through a symlink), fsync, then a rename
    (``overwrite``) or a hard link that fails where the name exists (no overwrite, even
    against a writer at the same moment). The file gets the permissions an ordinary ``open``
    would give it.

    Args:
        root: the directory the output belongs to (a run directory): it and every directory
            between it and ``path`` are opened without following symlinks, so a link planted
            at or inside it is refused, never written through.
    Raises:
        OutputExistsError: ``path`` exists and is not a regular file, or ``overwrite`` is
            False and it exists.
        OutputWriteError: it could not be written (a full disk, a symlink planted in
            ``root``), naming the file and why.
    """
    path = Path(path)
    _refuse_special(path, overwrite)
    try:
        top, parts = _below(path, None if root is None else Path(root))
        directory = _open_directory(top, parts)
    except (OSError, ValueError) as error:
        reason = "a symlink in the way" if getattr(error, "errno", None) in (
            errno.ELOOP, errno.ENOTDIR) else getattr(error, "strerror", None) or str(error)
        raise OutputWriteError(f"{path}: not written ({reason}); expected a directory that "
                               "linkbench created or was given") from None
    try:
        _write_in(directory, path, write, overwrite)
    finally:
        os.close(directory)
    return path


def _refuse_special(path: Path, overwrite: bool) -> None:
    try:
        status = os.lstat(path)
    except (FileNotFoundError, NotADirectoryError):
        return
    if not overwrite:
        raise OutputExistsError(f"{path}: exists; refusing to overwrite it")
    if stat.S_ISLNK(status.st_mode):
        return  # the rename replaces the link itself, never what it points to
    if not stat.S_ISREG(status.st_mode):
        raise OutputExistsError(f"{path}: {_kind(status.st_mode)}, not a regular file; "
                                "refusing to replace it")


def _write_in(directory: int, path: Path, write: Callable[[BinaryIO], None],
              overwrite: bool) -> None:
    temporary = temporary_name(path.name)
    try:
        handle = os.open(temporary, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW
                         | os.O_CLOEXEC, 0o666, dir_fd=directory)
        with os.fdopen(handle, "wb") as stream:
            write(stream)
            stream.flush()
            os.fsync(stream.fileno())
        if overwrite:
            os.replace(temporary, path.name, src_dir_fd=directory, dst_dir_fd=directory)
        else:
            os.link(temporary, path.name, src_dir_fd=directory, dst_dir_fd=directory,
                    follow_symlinks=False)
            os.unlink(temporary, dir_fd=directory)
    except FileExistsError:
        _discard(temporary, directory)
        raise OutputExistsError(f"{path}: exists (written by another process meanwhile); "
                                "refusing to overwrite it") from None
    except OSError as error:
        _discard(temporary, directory)
        raise OutputWriteError(f"{path}: not written ({error.strerror or error}); nothing "
                               "was replaced") from None
    except BaseException:
        _discard(temporary, directory)
        raise


def _discard(temporary: str, directory: int) -> None:
    try:
        os.unlink(temporary, dir_fd=directory)
    except OSError:
        pass


def _check_writable(path: Path, ancestor: Path, key: str, source: str) -> None:
    """Creates and removes a probe file in ``ancestor`` (the nearest existing directory of
    ``path``) under the very name form of the final temporary file; checks that the final
    name fits the file system and that there is room: permissions, read-only mounts, /proc,
    long names and full disks all answer before any work."""
    if not ancestor.is_dir():
        raise ConfigError(source, key, str(path), f"a path under a directory ({ancestor} is a "
                                                  "file)")
    for part in (path.relative_to(ancestor).parts if path != ancestor else ()):
        limit = _name_max(ancestor)
        if len(os.fsencode(part)) > limit:
            raise ConfigError(source, key, f"{part[:40]}... ({len(os.fsencode(part))} bytes)",
                              f"a name of at most {limit} bytes")
    probe = ancestor / temporary_name(path.name or "probe")
    try:
        os.close(os.open(probe, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW, 0o600))
        os.unlink(probe)
        free = os.statvfs(ancestor)
    except OSError as error:
        raise ConfigError(source, key, str(path),
                          f"a path linkbench can create ({ancestor}: {error.strerror})") from None
    if free.f_bavail * free.f_frsize < MIN_FREE_BYTES:
        raise ConfigError(source, key, str(path), f"room to write ({ancestor}: "
                          f"{free.f_bavail * free.f_frsize} bytes free, at least "
                          f"{MIN_FREE_BYTES} needed)")


def _name_max(directory: Path) -> int:
    try:
        return os.pathconf(directory, "PC_NAME_MAX")
    except (OSError, ValueError):
        return 255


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


def _same(output: Path, source: Path) -> bool:
    """Whether ``output`` is ``source`` or lies inside it (resolved; a hard link counts)."""
    resolved, within = output.resolve(), source.resolve()
    if resolved == within or within in resolved.parents:
        return True
    try:
        return os.path.samefile(output, source)
    except OSError:
        return False


def check_not_inputs(outputs: Mapping[str, str | Path | None], inputs: Iterable[str | Path],
                     source: str = "command line") -> None:
    """Refuses an output that is one of the command's inputs or lies inside an input
    directory (``report RUN --out RUN/manifest.json`` would replace the run with a table).

    Args:
        outputs: option -> output file (None where not given).
        inputs: the files and directories the command reads.
    Raises:
        ConfigError: naming the option, the output and the input.
    """
    inputs = [Path(p) for p in inputs]
    for key, path in outputs.items():
        if path is None:
            continue
        for read in inputs:
            if _same(Path(path), read):
                raise ConfigError(source, key, str(path), f"a path that is not an input of "
                                  f"this command ({read} is read)")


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
