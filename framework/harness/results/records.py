"""Typed, versioned reading of the files of a run directory: ``manifest.json`` and point files.

Every value read back is checked against the schema of the version that wrote it, so that a
hand-edited, truncated or non-UTF-8 file is a one-line ``ResultsError`` naming the file and the
key, never a traceback further on.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable, Mapping

from framework.core.errors import ResultsError
from framework.core.safe_read import load_json
from framework.harness.results.schema import MANIFEST, MEASURE, STATE, check, check_point_values

SCHEMA_VERSION = 7  # 2: bytes, light, IT, probe; 3: LC peak, queue lengths; 4: gates, cache,
# state; 5: the host (or pool) that measured each point (a run over several hosts), the host
# of a pool that ran it; 6: link creation's own memory, the LC peak over the timed runs only;
# 7: the scene (a scenario may sweep several) and its face count, the light storage and the
# light state's MiB in the dense and the sparse storage
READABLE_SCHEMAS = (2, 3, 4, 5, 6, 7)  # older runs are read (reports, compare); only the current is resumed
STATUSES = ("ok", "unchecked", "mismatch", "error")

_TEXT, _INT, _NUMBER, _FLAG = (str,), (int,), (int, float), (bool,)
# column -> (accepted types, may be null); bool is never an int or a number here.
ROW_TYPES: dict[str, tuple[tuple[type, ...], bool]] = {
    "run_id": (_TEXT, False), "point": (_TEXT, False), "scenario": (_TEXT, False),
    "bins": (_INT, False), "a_min": (_NUMBER, False), "a_min_label": (_TEXT, False),
    "method": (_TEXT, False), "push_down": (_INT, False), "backend": (_TEXT, False),
    "device": (_TEXT, False), "device_kind": (_TEXT, True), "mode": (_TEXT, False),
    "phase": (_TEXT, False), "repetition": (_INT, False), "stage": (_TEXT, False),
    "ms": (_NUMBER, False), "timing": (_TEXT, False), "bytes": (_NUMBER, True),
    "cache": (_TEXT, False), "host": (_TEXT, True),
}
SUMMARY_TYPES: dict[str, tuple[tuple[type, ...], bool]] = {
    "run_id": (_TEXT, False), "point": (_TEXT, False), "scenario": (_TEXT, False),
    "bins": (_INT, False), "a_min": (_NUMBER, False), "a_min_label": (_TEXT, False),
    "method": (_TEXT, False), "push_down": (_INT, False), "backend": (_TEXT, False),
    "device": (_TEXT, False), "device_kind": (_TEXT, True), "status": (_TEXT, False),
    "NP": (_INT, True), "NL": (_INT, True), "NL_before_reduction": (_INT, True),
    "MB": (_NUMBER, True), "rounds": (_INT, True), "peak_bytes": (_INT, True),
    "lc_peak_bytes": (_INT, True), "tree_size": (_INT, True), "queue_lengths": (_TEXT, True),
    "mismatched_links": (_INT, True), "notes": (_TEXT, True), "gates": (_TEXT, True),
    "cache": (_TEXT, True), "throttled": (_FLAG, True), "host": (_TEXT, True),
    "ran_on": (_TEXT, True), "lc_own_bytes": (_INT, True), "scene": (_TEXT, True),
    "faces": (_INT, True), "storage": (_TEXT, True), "light_MB_dense": (_NUMBER, True),
    "light_MB_sparse": (_NUMBER, True),
}
ROW_COLUMNS = tuple(ROW_TYPES)
SUMMARY_COLUMNS = tuple(SUMMARY_TYPES)
# Columns a file of an older schema may lack (read as missing values).
ADDED_SUMMARY_COLUMNS = {3: ("lc_peak_bytes", "tree_size", "queue_lengths"),
                         4: ("gates", "cache", "throttled"), 5: ("host", "ran_on"),
                         6: ("lc_own_bytes",),
                         7: ("scene", "faces", "storage", "light_MB_dense", "light_MB_sparse")}
ADDED_ROW_COLUMNS = {4: ("cache",), 5: ("host",)}


def _added_since(added: Mapping[int, tuple[str, ...]], version: int) -> set[str]:
    return {c for v, columns in added.items() if v > version for c in columns}


def summary_columns(version: int) -> tuple[str, ...]:
    """The summary columns a point of schema ``version`` must have."""
    added = _added_since(ADDED_SUMMARY_COLUMNS, version)
    return tuple(c for c in SUMMARY_COLUMNS if c not in added)


def row_columns(version: int) -> tuple[str, ...]:
    """The timing-row columns a point of schema ``version`` must have."""
    added = _added_since(ADDED_ROW_COLUMNS, version)
    return tuple(c for c in ROW_COLUMNS if c not in added)


def read_json(path: Path, what: str, root: Path | None = None) -> Any:
    """The JSON document in ``path`` (``framework.core.safe_read.load_json``: a regular file
    of bounded size, depth and values; no symlink out of ``root``).

    Raises:
        FileNotFoundError: there is no such file.
        ResultsError: unreadable, not a regular file, too large, not UTF-8 or not JSON,
            naming the file.
    """
    return load_json(path, what, root)


def _schema(path: Path, document: Any) -> int:
    version = document.get("schema_version") if isinstance(document, dict) else None
    if isinstance(version, bool) or version not in READABLE_SCHEMAS:
        raise ResultsError(f"{path}: schema_version {version!r}, expected one of "
                           f"{list(READABLE_SCHEMAS)}")
    return version


def _check_value(path: Path, key: str, value: Any, types: tuple[type, ...], nullable: bool) -> None:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        if nullable:
            return
        raise ResultsError(f"{path}: {key}: got {value!r}, expected a value")
    numeric = types in (_INT, _NUMBER)
    ok = isinstance(value, types) and not (numeric and isinstance(value, bool))
    if types == _INT and isinstance(value, float) and value.is_integer():
        ok = True  # pandas writes integer columns with missing values as floats
    if not ok:
        names = " or ".join(t.__name__ for t in types)
        raise ResultsError(f"{path}: {key}: got {value!r}, expected {names}"
                           f"{' or null' if nullable else ''}")


def check_records(path: Path, key: str, records: Any, columns: Iterable[str],
                  types: Mapping[str, tuple[tuple[type, ...], bool]]) -> None:
    """Each record of ``records`` is a mapping with ``columns``, of their types.

    Raises:
        ResultsError: naming ``path`` and ``key[index].column``.
    """
    if not isinstance(records, list):
        raise ResultsError(f"{path}: {key}: got {type(records).__name__}, expected a list")
    columns = tuple(columns)
    for index, record in enumerate(records):
        if not isinstance(record, dict):
            raise ResultsError(f"{path}: {key}[{index}] is {type(record).__name__}, "
                               "expected a mapping")
        absent = [c for c in columns if c not in record]
        if absent:
            raise ResultsError(f"{path}: {key}[{index}] lacks columns {absent}")
        for column in columns:
            _check_value(path, f"{key}[{index}].{column}", record[column], *types[column])


@dataclass(frozen=True)
class PointFile:
    """One point file, read back and checked.

    Attributes:
        version: the schema version it was written with.
        summary: the point's summary (``SUMMARY_COLUMNS`` of that version).
        rows: its timing rows (``ROW_COLUMNS`` of that version).
        measure: the measure settings it was measured with (schema 4; else None).
        state: the device state before and after it (schema 4; else None).
    """

    version: int
    summary: dict[str, Any]
    rows: list[dict[str, Any]]
    measure: dict[str, Any] | None = None
    state: dict[str, Any] | None = None


def read_point(path: Path, root: Path | None = None) -> PointFile:
    """Reads and checks one point file: types, then the validity rules of
    ``schema.check_point_values`` (finite positive times, counts in range).

    Args:
        root: the run directory; a symlink out of it is refused.
    Raises:
        ResultsError: unreadable, of an unknown schema, or a key missing, of the wrong type or
            out of range, naming the file and the key.
    """
    document = read_json(path, "point file", root)
    version = _schema(path, document)
    missing = [k for k in ("summary", "rows") if k not in document]
    if missing:
        raise ResultsError(f"{path}: missing {missing}")
    check_records(path, "summary", [document["summary"]], summary_columns(version), SUMMARY_TYPES)
    status = document["summary"]["status"]
    if status not in STATUSES:
        raise ResultsError(f"{path}: summary.status: got {status!r}, expected one of "
                           f"{list(STATUSES)}")
    check_records(path, "rows", document["rows"], row_columns(version), ROW_TYPES)
    check(path, "measure", document.get("measure"), MEASURE)
    check(path, "state", document.get("state"), STATE)
    check_point_values(path, document["summary"], document["rows"])
    return PointFile(version, document["summary"], document["rows"], document.get("measure"),
                     document.get("state"))


def read_manifest(path: Path, root: Path | None = None) -> dict[str, Any]:
    """Reads and checks ``manifest.json`` (``schema.MANIFEST``).

    Raises:
        FileNotFoundError: there is no such file.
        ResultsError: unreadable, of an unknown schema, or a key missing or of the wrong type.
    """
    manifest = read_json(path, "manifest", root)
    version = _schema(path, manifest)
    for key, kind in (("run_id", str), ("command", str), ("scenario", dict),
                      ("environment", dict), ("resolved", dict), ("amendments", list),
                      ("hosts", dict), ("pools", dict)):
        if key in manifest and not isinstance(manifest[key], kind):
            raise ResultsError(f"{path}: {key}: got {type(manifest[key]).__name__}, expected "
                               f"{kind.__name__}")
    check(path, "", manifest, MANIFEST)
    if version >= 4 and "resolved" in manifest \
            and not isinstance(manifest.get("resolved_digest"), str):
        raise ResultsError(f"{path}: resolved_digest: got {manifest.get('resolved_digest')!r}, "
                           "expected the digest of 'resolved'")
    return manifest
