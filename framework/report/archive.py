"""Reading a card's archive (``framework.harness.results.archive``) back, under the rules of
``framework.core.safe_read``.

An archive is a directory or a ``.tar.gz`` of one. A ``.tar.gz`` is extracted into a temporary
directory that lives as long as the ``opened`` context: only regular files and directories,
every name relative and without ``..``, no link of any kind, each file at most
``safe_read.MAX_BYTES`` and all of them at most ``MAX_TOTAL`` bytes in at most ``MAX_MEMBERS``
members. A directory is held to the same rules (a symlink in it is refused, whether or not it
leads out). Every refusal is one ``ResultsError`` line naming the archive and the member.
"""

from __future__ import annotations

import os
import stat
import tarfile
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path, PurePosixPath
from typing import Any

from framework.core.errors import ResultsError
from framework.core.safe_read import MAX_BYTES, kind_of, load_json, open_regular
from framework.harness.results.archive import ARCHIVE_DOCUMENT, MANIFEST_NAME, STATUSES
from framework.harness.results.schema import check

MAX_TOTAL = 512 * 2 ** 20
MAX_MEMBERS = 20_000
MAX_COMPRESSED = 128 * 2 ** 20


@dataclass(frozen=True)
class Archive:
    """An archive opened for reading: its directory (extracted where it was a ``.tar.gz``),
    its manifest (``ARCHIVE_DOCUMENT``) and where it came from."""

    root: Path
    manifest: dict[str, Any]
    source: Path

    def parts(self, kind: str, status: str | None = "ok") -> list[dict[str, Any]]:
        """The manifest's parts of ``kind`` (with ``status``; None: any), in its order."""
        return [p for p in self.manifest["parts"]
                if p["kind"] == kind and (status is None or p["status"] == status)]

    def path(self, part: dict[str, Any]) -> Path:
        """Where ``part`` lies in the archive."""
        return self.root / part["path"]


def is_archive(source: Path) -> bool:
    """Whether ``source`` names an archive: a ``.tar.gz`` file, or a directory holding
    ``archive.json``."""
    if source.is_dir():
        return (source / MANIFEST_NAME).exists()
    return source.name.endswith(".tar.gz")


def _member_name(archive: Path, member: tarfile.TarInfo) -> PurePosixPath:
    """The member's name, refused where it is absolute, climbs out or is not a file or
    directory."""
    name = PurePosixPath(member.name)
    if name.is_absolute() or ".." in name.parts or "\\" in member.name or not name.parts:
        raise ResultsError(f"{archive}: member {member.name!r} leads out of the archive; "
                           "expected a relative name without '..'")
    if not (member.isreg() or member.isdir()):
        kind = "a link" if member.issym() or member.islnk() else "a device or FIFO"
        raise ResultsError(f"{archive}: member {member.name!r} is {kind}; expected regular "
                           "files and directories only")
    if member.size > MAX_BYTES:
        raise ResultsError(f"{archive}: member {member.name!r} is {member.size} bytes, "
                           f"expected at most {MAX_BYTES}")
    return name


def _extract(archive: Path, target: Path) -> None:
    """Extracts the ``.tar.gz`` ``archive`` into the empty directory ``target`` under the
    module's rules, writing each file anew (never through a link)."""
    total, count = 0, 0
    with open_regular(archive, "archive", MAX_COMPRESSED) as stream, \
            tarfile.open(fileobj=stream, mode="r:gz") as tar:
        for member in tar:
            count += 1
            name = _member_name(archive, member)
            total += member.size
            if count > MAX_MEMBERS or total > MAX_TOTAL:
                raise ResultsError(f"{archive}: more than {MAX_MEMBERS} members or "
                                   f"{MAX_TOTAL} bytes; expected a card's archive")
            path = target.joinpath(*name.parts)
            if member.isdir():
                path.mkdir(parents=True, exist_ok=True)
                continue
            path.parent.mkdir(parents=True, exist_ok=True)
            source = tar.extractfile(member)
            handle = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW, 0o644)
            with os.fdopen(handle, "wb") as out:
                out.write(source.read(MAX_BYTES + 1))


def _check_directory(root: Path) -> None:
    """Holds an archive directory to the rules of an extracted one."""
    total, count = 0, 0
    for base, directories, files in os.walk(root):
        for name in [*directories, *files]:
            path = Path(base) / name
            mode = os.lstat(path).st_mode
            count += 1
            if not (stat.S_ISREG(mode) or stat.S_ISDIR(mode)):
                raise ResultsError(f"{root}: {path.relative_to(root)} is {kind_of(mode)}; "
                                   "expected regular files and directories only")
            total += os.lstat(path).st_size if stat.S_ISREG(mode) else 0
        if count > MAX_MEMBERS or total > MAX_TOTAL:
            raise ResultsError(f"{root}: more than {MAX_MEMBERS} files or {MAX_TOTAL} bytes; "
                               "expected a card's archive")


def read_manifest(root: Path, source: Path) -> dict[str, Any]:
    """``archive.json`` of the archive at ``root``, checked against ``ARCHIVE_DOCUMENT``, every
    part's status known and its path inside the archive.

    Raises:
        ResultsError: no manifest, or a malformed one.
    """
    try:
        manifest = load_json(root / MANIFEST_NAME, "archive manifest", root)
    except FileNotFoundError:
        raise ResultsError(f"{source}: no {MANIFEST_NAME}; expected an archive of "
                           "reports/gpu/publish.sh") from None
    check(f"{source}: {MANIFEST_NAME}", "archive", manifest, ARCHIVE_DOCUMENT)
    for index, part in enumerate(manifest["parts"]):
        path = PurePosixPath(part["path"])
        if part["status"] not in STATUSES or path.is_absolute() or ".." in path.parts:
            raise ResultsError(f"{source}: {MANIFEST_NAME}: parts[{index}]: status "
                               f"{part['status']!r}, path {part['path']!r}; expected one of "
                               f"{list(STATUSES)} and a path inside the archive")
    return manifest


@contextmanager
def opened(source: str | Path) -> Iterator[Archive]:
    """The archive at ``source`` (a directory or a ``.tar.gz``), extracted where needed into a
    temporary directory removed on leaving the context.

    Raises:
        ResultsError: see the module's rules.
    """
    source = Path(source)
    if source.is_dir():
        _check_directory(source)
        yield Archive(source, read_manifest(source, source), source)
        return
    with tempfile.TemporaryDirectory(prefix="linkbench-archive-") as scratch:
        root = Path(scratch)
        try:
            _extract(source, root)
        except (tarfile.TarError, EOFError, OSError) as error:
            if isinstance(error, FileNotFoundError) and not source.exists():
                raise ResultsError(f"{source}: no such archive") from None
            raise ResultsError(f"{source}: unreadable archive ({type(error).__name__}: "
                               f"{str(error)[:120]})") from None
        yield Archive(root, read_manifest(root, source), source)


__all__ = ["Archive", "MAX_TOTAL", "is_archive", "opened", "read_manifest"]
