"""Results on disk: a versioned, tidy schema, written atomically, never overwritten.

A run directory holds:
    manifest.json          schema version, run id, command, scenario, environment
    points/<id>.json       one per finished (point x backend x device): summary + timing rows
    results.csv            every timing row of the finished points (tidy, one row per
                           point x backend x device x mode x phase x repetition x stage);
                           ``bytes`` is what the timed work moved (backend's own count, else
                           empty), so bytes / ms is a bandwidth; phase ``probe`` rows time the
                           device's copy bandwidth
    summary.csv            one row per point x backend x device: counts, status, gate notes
    results.json           both tables and the manifest, for tools

Point files are the source of truth; the tables are rebuilt from them after every point, so an
interrupted sweep keeps what it finished and ``--resume`` continues it.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Iterable

import pandas as pd

from framework.core.atomic import write_file
from framework.core.errors import ResultsError

SCHEMA_VERSION = 3  # 2: the bytes row column, light, IT and probe rows; 3: LC peak, queue lengths
READABLE_SCHEMAS = (2, 3)  # older runs are read (reports, compare); only the current is resumed
ROW_COLUMNS = ("run_id", "point", "scenario", "bins", "a_min", "a_min_label", "method",
               "push_down", "backend", "device", "device_kind", "mode", "phase", "repetition",
               "stage", "ms", "timing", "bytes")
SUMMARY_COLUMNS = ("run_id", "point", "scenario", "bins", "a_min", "a_min_label", "method",
                   "push_down", "backend", "device", "device_kind", "status", "NP", "NL",
                   "NL_before_reduction", "MB", "rounds", "peak_bytes", "lc_peak_bytes",
                   "tree_size", "queue_lengths", "mismatched_links", "notes")
# Summary columns a point of an older schema may lack (read as missing values).
ADDED_SUMMARY_COLUMNS = {3: ("lc_peak_bytes", "tree_size", "queue_lengths")}
STATUSES = ("ok", "unchecked", "mismatch", "error")


def write_atomic(path: Path, data: str | bytes, overwrite: bool = True) -> None:
    """Writes ``data`` to ``path`` atomically (``framework.core.atomic.write_file``).

    Raises:
        FileExistsError: ``overwrite`` is False and ``path`` exists.
    """
    path = Path(path)
    if not overwrite and path.exists():
        raise FileExistsError(f"{path} exists; refusing to overwrite it")
    payload = data.encode() if isinstance(data, str) else data
    write_file(path, lambda stream: stream.write(payload))


def point_id(point_key: str, backend: str, device: str) -> str:
    """File-safe identifier of one point x backend x device."""
    return f"{backend}__{device.replace(':', '-')}__{point_key}"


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
        """
        if self.path.exists() and any(self.path.iterdir()):
            raise ResultsError(f"{self.path} exists and is not empty; pass --resume to continue "
                               "that run, or choose another --out")
        (self.path / "points").mkdir(parents=True, exist_ok=True)
        write_atomic(self.manifest_path, json.dumps({"schema_version": SCHEMA_VERSION, **manifest},
                                                    indent=2, default=str), overwrite=False)

    def manifest(self) -> dict[str, Any]:
        """The run's manifest, validated.

        Raises:
            ResultsError: missing, unreadable or of another schema version.
        """
        try:
            manifest = json.loads(self.manifest_path.read_text())
        except FileNotFoundError:
            raise ResultsError(f"{self.path}: no manifest.json; not a linkbench run directory") from None
        except (OSError, json.JSONDecodeError) as error:
            raise ResultsError(f"{self.manifest_path}: unreadable ({error})") from None
        version = manifest.get("schema_version") if isinstance(manifest, dict) else None
        if version not in READABLE_SCHEMAS:
            raise ResultsError(f"{self.manifest_path}: schema_version {version!r}, "
                               f"expected one of {list(READABLE_SCHEMAS)}")
        return manifest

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

    def write_point(self, ident: str, summary: dict[str, Any], rows: list[dict[str, Any]]) -> None:
        """Stores one finished point (atomically, never overwriting)."""
        document = {"schema_version": SCHEMA_VERSION, "summary": summary, "rows": rows}
        write_atomic(self.path / "points" / f"{ident}.json",
                     json.dumps(document, default=_json_default), overwrite=False)

    def read_points(self) -> tuple[pd.DataFrame, pd.DataFrame]:
        """(timing rows, summaries) of every finished point.

        Raises:
            ResultsError: a point file is malformed, naming it and what is wrong.
        """
        rows: list[dict[str, Any]] = []
        summaries: list[dict[str, Any]] = []
        for path in sorted((self.path / "points").glob("*.json")):
            document = _read_point(path)
            summaries.append(document["summary"])
            rows.extend(document["rows"])
        return (pd.DataFrame(rows, columns=list(ROW_COLUMNS)),
                pd.DataFrame(summaries, columns=list(SUMMARY_COLUMNS)))

    def write_tables(self) -> tuple[pd.DataFrame, pd.DataFrame]:
        """Rebuilds results.csv, summary.csv and results.json from the point files."""
        rows, summaries = self.read_points()
        write_atomic(self.path / "results.csv", rows.to_csv(index=False))
        write_atomic(self.path / "summary.csv", summaries.to_csv(index=False))
        document = {"schema_version": SCHEMA_VERSION, "manifest": self.manifest(),
                    "summary": summaries.to_dict(orient="records"),
                    "rows": rows.to_dict(orient="records")}
        write_atomic(self.path / "results.json", json.dumps(document, default=_json_default))
        return rows, summaries


def _json_default(value: Any) -> Any:
    if hasattr(value, "item"):
        return value.item()
    return str(value)


def _read_point(path: Path) -> dict[str, Any]:
    try:
        document = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as error:
        raise ResultsError(f"{path}: unreadable point file ({error})") from None
    version = document.get("schema_version") if isinstance(document, dict) else None
    if version not in READABLE_SCHEMAS:
        raise ResultsError(f"{path}: schema_version {version!r}, expected one of "
                           f"{list(READABLE_SCHEMAS)}")
    missing = [k for k in ("summary", "rows") if k not in document]
    if missing:
        raise ResultsError(f"{path}: missing {missing}")
    _check_columns(path, "summary", [document["summary"]], summary_columns(version))
    _check_columns(path, "rows", document["rows"], ROW_COLUMNS)
    return document


def summary_columns(version: int) -> tuple[str, ...]:
    """The summary columns a point of schema ``version`` must have."""
    added = {c for v, columns in ADDED_SUMMARY_COLUMNS.items() if v > version for c in columns}
    return tuple(c for c in SUMMARY_COLUMNS if c not in added)


def _check_columns(path: Path, key: str, records: Iterable[Any], columns: tuple[str, ...]) -> None:
    for index, record in enumerate(records):
        if not isinstance(record, dict):
            raise ResultsError(f"{path}: {key}[{index}] is {type(record).__name__}, expected a mapping")
        absent = [c for c in columns if c not in record]
        if absent:
            raise ResultsError(f"{path}: {key}[{index}] lacks columns {absent}")
