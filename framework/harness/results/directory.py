"""Results on disk: a versioned, tidy schema, written atomically, never overwritten.

A run directory holds:
    manifest.json          schema version, run id, command, scenario, environment (and, for
                           a run over a cluster, ``hosts``: one environment per host)
    points/<id>.json       one per finished (point x backend x device): summary, timing rows,
                           the measure settings and the device state before and after
    points/<id>.json.corrupt  a point file that could not be read back, set aside by a resume
    results.csv            every timing row of the finished points (tidy, one row per
                           point x backend x device x mode x phase x repetition x stage);
                           ``bytes`` is what the timed work moved (backend's own count, else
                           empty), so bytes / ms is a bandwidth; phase ``probe`` rows time the
                           device's copy bandwidth
    summary.csv            one row per point x backend x device: counts, status, gate notes
    results.json           both tables and the manifest, for tools

Point files are the source of truth; the tables are rebuilt from them after every point, so an
interrupted sweep keeps what it finished and ``--resume`` continues it.

A scenario's name becomes a path only through ``safe_name``: the default run directory is
``results/<safe name>-<date>``, always one level inside ``results/``; the manifest keeps the name
as it was written.
"""

from __future__ import annotations

import json
import os
import re
from pathlib import Path
from typing import Any

import pandas as pd

from framework.core.atomic import check_output_directory, make_directory, write_file
from framework.core.errors import ResultsError
from framework.harness.results import lock as run_lock
from framework.harness.results.records import (
    READABLE_SCHEMAS,
    ROW_COLUMNS,
    SCHEMA_VERSION,
    STATUSES,
    SUMMARY_COLUMNS,
    read_manifest,
    read_point,
    summary_columns,
)
from framework.harness.results.schema import check_unique

__all__ = ["ROW_COLUMNS", "SCHEMA_VERSION", "READABLE_SCHEMAS", "STATUSES", "SUMMARY_COLUMNS",
           "RunDirectory", "point_id", "safe_name", "summary_columns", "write_atomic"]
CORRUPT_SUFFIX = ".corrupt"
MAX_POINT_FILES = 1_000_000  # far above any sweep; with MAX_POINTS_BYTES, a report stays in
MAX_POINTS_BYTES = 2 ** 30  # a few GB of memory however many files were planted
MAX_NAME = 64
_UNSAFE = re.compile(r"[^A-Za-z0-9._-]")


def safe_name(name: str, fallback: str = "run") -> str:
    """``name`` as one path component: every character outside ``[A-Za-z0-9._-]`` becomes
    ``_``, leading dots and dashes are dropped (no hidden files, ``..`` or option-like names),
    at most MAX_NAME characters; ``fallback`` where nothing is left.

    ``/tmp/escaped`` -> ``_tmp_escaped``, ``../x`` -> ``_x``, ``a/b/c`` -> ``a_b_c``.
    """
    slug = _UNSAFE.sub("_", str(name)).lstrip(".-")[:MAX_NAME]
    return slug or fallback


def write_atomic(path: Path, data: str | bytes, overwrite: bool = True,
                 root: Path | None = None) -> None:
    """Writes ``data`` to ``path`` atomically (``framework.core.atomic.write_file``; with
    ``root``, never through a symlink at or below it).

    Raises:
        OutputExistsError: ``overwrite`` is False and ``path`` exists (a FileExistsError).
        OutputWriteError: it could not be written.
    """
    payload = data.encode() if isinstance(data, str) else data
    write_file(Path(path), lambda stream: stream.write(payload), overwrite, root)


def point_id(point_key: str, backend: str, device: str, host: str | None = None) -> str:
    """File-safe identifier of one point x backend x device (no path separator in it); a run
    over several hosts names the host first (``<host>__<backend>__...``)."""
    ident = f"{backend}__{device.replace(':', '-')}__{point_key}".replace("/", "_")
    return f"{safe_name(host, 'host')}__{ident}" if host else ident


class RunDirectory:
    """A results directory: create it for a new run or open it to resume or report."""

    def __init__(self, path: str | Path):
        self.path = Path(path)

    @property
    def manifest_path(self) -> Path:
        return self.path / "manifest.json"

    def create(self, manifest: dict[str, Any]) -> None:
        """Starts a new run; refuses a directory that already holds files.

        Raises:
            ResultsError: the directory exists and is not empty.
            ConfigError: the path is a file, lies below one, or cannot be written.
        """
        check_output_directory(self.path, "--out")
        self.path.parent.mkdir(parents=True, exist_ok=True)  # the output root: the user's
        try:
            self.path.mkdir()
        except FileExistsError:
            self.check_layout()
            if any(p.name != run_lock.LOCK_NAME for p in self.path.iterdir()):
                raise ResultsError(f"{self.path} exists and is not empty; pass --resume to "
                                   "continue that run, or choose another --out") from None
        run_lock.lock(self.path)
        make_directory(self.path, "points")
        self._write("manifest.json", json.dumps({"schema_version": SCHEMA_VERSION, **manifest},
                                                indent=2, default=str), overwrite=False)

    def _write(self, name: str, data: str | bytes, overwrite: bool = True) -> None:
        """Writes ``name`` (relative) inside the run directory, never through a symlink."""
        write_atomic(self.path / name, data, overwrite, root=self.path)

    def check_layout(self) -> None:
        """Refuses a run directory, or its ``points/``, that is a symlink (planted: linkbench
        never makes one), before anything is read, moved or written through it.

        Raises:
            ResultsError: naming the link and where it leads.
        """
        for path in (self.path, self.path / "points"):
            if path.is_symlink():
                raise ResultsError(f"{path}: a symlink (to {os.path.realpath(path)}); expected "
                                   "the run's own directory, which linkbench never links")

    def lock(self) -> None:
        """Takes the run directory's lock for this process (``harness.results.lock``).

        Raises:
            ResultsError: another process writes this run, naming it; or a planted symlink.
        """
        self.check_layout()
        run_lock.lock(self.path)

    def release(self) -> None:
        """Gives the run directory's lock back."""
        run_lock.release(self.path)

    def manifest(self) -> dict[str, Any]:
        """The run's manifest, validated (``framework.harness.results.records.read_manifest``).

        Raises:
            ResultsError: missing, unreadable, of another schema version or malformed.
        """
        try:
            return read_manifest(self.manifest_path, self.path)
        except FileNotFoundError:
            raise ResultsError(f"{self.path}: no manifest.json; not a linkbench run directory") from None

    def update_manifest(self, manifest: dict[str, Any]) -> None:
        """Replaces the manifest (atomically): a resume that adds points records it."""
        self._write("manifest.json", json.dumps(manifest, indent=2, default=str))

    def check_resumable(self) -> None:
        """Raises ResultsError unless the run was written with the current schema (a resumed
        run must not mix point files of two schemas)."""
        version = self.manifest().get("schema_version")
        if version != SCHEMA_VERSION:
            raise ResultsError(f"{self.manifest_path}: schema_version {version}, written by an "
                               f"older linkbench; it can be reported but not resumed (expected "
                               f"{SCHEMA_VERSION})")

    def finished(self) -> set[str]:
        """Identifiers of the points already written."""
        return {p.stem for p in (self.path / "points").glob("*.json")}

    def set_aside_corrupt(self) -> list[str]:
        """Moves every point file that cannot be read back aside, as ``<id>.json.corrupt``
        (``.corrupt-2`` ... where taken), so that its point is measured again.

        Returns:
            One line per file moved: its name, the new name and what is wrong with it.
        """
        moved = []
        for path in sorted((self.path / "points").glob("*.json")):
            try:
                read_point(path, self.path)
            except ResultsError as error:
                target = path.with_name(path.name + CORRUPT_SUFFIX)
                counter = 2
                while target.exists():
                    target = path.with_name(f"{path.name}{CORRUPT_SUFFIX}-{counter}")
                    counter += 1
                path.rename(target)
                reason = str(error).removeprefix(f"{path}: ")
                moved.append(f"{path.name} -> {target.name} ({reason}); measured again")
        return moved

    def write_point(self, ident: str, summary: dict[str, Any], rows: list[dict[str, Any]],
                    measure: dict[str, Any] | None = None,
                    state: dict[str, Any] | None = None) -> None:
        """Stores one finished point (atomically, never overwriting), with the measure
        settings it was measured with and the device state before and after it."""
        document = {"schema_version": SCHEMA_VERSION, "summary": summary, "rows": rows,
                    "measure": measure, "state": state}
        self._write(f"points/{ident}.json", json.dumps(document, default=_json_default),
                    overwrite=False)

    def point_files(self) -> list:
        """Every point file, read back and checked (``records.PointFile``).

        Raises:
            ResultsError: a point file is malformed, or two hold the same point, naming it
                and the key.
        """
        paths = sorted((self.path / "points").glob("*.json"))
        total = sum(p.lstat().st_size for p in paths)
        if len(paths) > MAX_POINT_FILES or total > MAX_POINTS_BYTES:
            raise ResultsError(f"{self.path / 'points'}: {len(paths)} point files of {total} "
                               f"bytes, expected at most {MAX_POINT_FILES} files and "
                               f"{MAX_POINTS_BYTES} bytes")
        points = [read_point(path, self.path) for path in paths]
        check_unique((path, point.summary) for path, point in zip(paths, points))
        return points

    def read_points(self) -> tuple[pd.DataFrame, pd.DataFrame]:
        """(timing rows, summaries) of every finished point.

        Raises:
            ResultsError: a point file is malformed, naming it and what is wrong.
        """
        rows: list[dict[str, Any]] = []
        summaries: list[dict[str, Any]] = []
        for point in self.point_files():
            summaries.append(point.summary)
            rows.extend(point.rows)
        return (pd.DataFrame(rows, columns=list(ROW_COLUMNS)),
                pd.DataFrame(summaries, columns=list(SUMMARY_COLUMNS)))

    def write_tables(self) -> tuple[pd.DataFrame, pd.DataFrame]:
        """Rebuilds results.csv, summary.csv and results.json from the point files."""
        rows, summaries = self.read_points()
        self._write("results.csv", rows.to_csv(index=False))
        self._write("summary.csv", summaries.to_csv(index=False))
        document = {"schema_version": SCHEMA_VERSION, "manifest": self.manifest(),
                    "summary": summaries.to_dict(orient="records"),
                    "rows": rows.to_dict(orient="records")}
        self._write("results.json", json.dumps(document, default=_json_default))
        return rows, summaries


def _json_default(value: Any) -> Any:
    if hasattr(value, "item"):
        return value.item()
    return str(value)
