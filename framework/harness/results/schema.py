"""The typed schema of what a run directory holds beyond its tables' columns (the manifest, a
point's measure settings and device state), and the validity rules every reader of points
applies (report and compare alike).

A spec is a tuple of types (``(str,)``; bool is never a number), ``Nullable(spec)``,
``ListOf(spec)`` or ``MappingOf(values, known)``: a mapping whose ``known`` keys have their own
specs and whose other values follow ``values`` (None: anything). ``check`` walks a value
against a spec and raises one ``ResultsError`` naming the file and the dotted key.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Mapping

from framework.core.config import MAX_BINS, STORAGES
from framework.core.errors import ResultsError

TEXT, INT, NUMBER, FLAG = (str,), (int,), (int, float), (bool,)
MAX_COUNT = 10 ** 13  # links, patches, bytes: far above any memory that could hold them
METHODS = ("ar", "iv")
PUSH_DOWNS = (0, 1, 2)


@dataclass(frozen=True)
class Nullable:
    """``spec`` or null."""

    spec: Any


@dataclass(frozen=True)
class ListOf:
    """A list whose items follow ``spec``."""

    spec: Any


@dataclass(frozen=True)
class MappingOf:
    """A mapping with string keys: ``known`` keys follow their specs, the others ``values``
    (None: any value); ``required`` keys must be present."""

    values: Any = None
    known: Mapping[str, Any] = field(default_factory=dict)
    required: tuple[str, ...] = ()


def _type_name(spec: Any) -> str:
    if isinstance(spec, Nullable):
        return f"{_type_name(spec.spec)} or null"
    if isinstance(spec, ListOf):
        return "a list"
    if isinstance(spec, MappingOf):
        return "a mapping"
    return " or ".join(t.__name__ for t in spec)


def _shown(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else f"{text[:60]}... ({len(text)} characters)"


def check(path: str | Path, key: str, value: Any, spec: Any) -> None:
    """Raises ResultsError (naming ``path`` and ``key``) unless ``value`` follows ``spec``."""
    if isinstance(spec, Nullable):
        if value is not None:
            check(path, key, value, spec.spec)
        return
    if isinstance(spec, ListOf):
        if not isinstance(value, list):
            raise ResultsError(f"{path}: {key}: got {_shown(value)}, expected a list")
        for index, item in enumerate(value):
            check(path, f"{key}[{index}]", item, spec.spec)
        return
    if isinstance(spec, MappingOf):
        _check_mapping(path, key, value, spec)
        return
    numeric = spec in (INT, NUMBER)
    if not isinstance(value, spec) or (numeric and isinstance(value, bool)):
        raise ResultsError(f"{path}: {key}: got {_shown(value)}, expected {_type_name(spec)}")


def _check_mapping(path: str | Path, key: str, value: Any, spec: MappingOf) -> None:
    if not isinstance(value, dict):
        raise ResultsError(f"{path}: {key}: got {_shown(value)}, expected a mapping")
    absent = [name for name in spec.required if name not in value]
    if absent:
        raise ResultsError(f"{path}: {key or 'top level'}: missing {absent}")
    for name, item in value.items():
        inner = spec.known.get(name, spec.values)
        if inner is not None:
            check(path, f"{key}.{name}" if key else str(name), item, inner)


_ENVIRONMENT = MappingOf(known={
    "date": Nullable(TEXT), "host": Nullable(TEXT), "platform": Nullable(TEXT),
    "cpu": Nullable(TEXT), "cpu_count": Nullable(INT), "python": Nullable(TEXT),
    "packages": Nullable(MappingOf(Nullable(TEXT))), "commit": Nullable(TEXT),
    "backends": Nullable(MappingOf(MappingOf(known={"devices": ListOf(MappingOf())}))),
    "switches": Nullable(MappingOf(TEXT)), "cpu_state": Nullable(MappingOf())})
_AMENDMENT = MappingOf(known={"date": TEXT, "command": TEXT, "resolved": MappingOf(),
                              "resolved_digest": TEXT, "added": Nullable(ListOf(TEXT))},
                       required=("resolved",))
MANIFEST = MappingOf(required=("run_id",), known={
    "run_id": TEXT, "command": TEXT,
    "scenario": MappingOf(known={"name": Nullable(TEXT), "source": Nullable(TEXT),
                                 "description": Nullable(TEXT),
                                 "raw": Nullable(MappingOf())}),
    "environment": _ENVIRONMENT, "resolved": MappingOf(), "resolved_digest": TEXT,
    "amendments": ListOf(_AMENDMENT), "hosts": MappingOf(_ENVIRONMENT),
    "pools": MappingOf(), "unavailable_backends": Nullable(MappingOf(Nullable(TEXT)))})
_CPU = Nullable(MappingOf(known={"governor": Nullable(TEXT),
                                 "loadavg": Nullable(ListOf(NUMBER))}))
_GPU = Nullable(MappingOf(known={"name": TEXT, "driver": Nullable(TEXT),
                                 "throttle_reasons": Nullable(ListOf(TEXT)),
                                 "unavailable": Nullable(TEXT)}))
_DEVICE_STATE = Nullable(MappingOf(known={"cpu": _CPU, "gpu": _GPU}))
STATE = Nullable(MappingOf(known={"before": _DEVICE_STATE, "after": _DEVICE_STATE}))
MEASURE = Nullable(MappingOf(known={"modes": ListOf(TEXT), "warmup": INT, "repeats": INT,
                                    "bounces": Nullable(INT), "check": FLAG}))


def _finite(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) \
        and math.isfinite(value)


def _bad(path: str | Path, key: str, value: Any, expected: str) -> ResultsError:
    return ResultsError(f"{path}: {key}: got {_shown(value)}, expected {expected}")


def check_config(path: str | Path, key: str, record: Mapping[str, Any]) -> None:
    """A record's configuration is one linkbench runs: bins n = 4 k^2, A_min > 0, a method
    and a push-down it knows."""
    bins = record.get("bins")
    k = math.isqrt(bins // 4) if _finite(bins) and bins >= 4 else 0
    if not _finite(bins) or float(bins) != int(bins) or not 4 <= bins <= MAX_BINS \
            or 4 * k * k != int(bins):
        raise _bad(path, f"{key}.bins", bins, f"n = 4 k^2 (4, 16, 64, ...), at most {MAX_BINS}")
    a_min = record.get("a_min")
    if not _finite(a_min) or a_min <= 0:
        raise _bad(path, f"{key}.a_min", a_min, "a finite area > 0")
    if record.get("method") not in METHODS:
        raise _bad(path, f"{key}.method", record.get("method"), f"one of {list(METHODS)}")
    if record.get("push_down") not in PUSH_DOWNS:
        raise _bad(path, f"{key}.push_down", record.get("push_down"), "0, 1 or 2")


def check_counts(path: str | Path, key: str, record: Mapping[str, Any],
                 columns: Iterable[str]) -> None:
    """Counts (``columns``) absent, null or NaN, or whole numbers in [0, MAX_COUNT]."""
    for column in columns:
        value = record.get(column)
        if value is None or (isinstance(value, float) and math.isnan(value)):
            continue
        if not _finite(value) or value < 0 or value > MAX_COUNT or float(value) != int(value):
            raise _bad(path, f"{key}.{column}", value, f"a count in [0, {MAX_COUNT}]")


def check_times(path: str | Path, key: str, rows: list[Mapping[str, Any]]) -> None:
    """Every row's ``ms`` is finite and >= 0, and > 0 for a measured repetition (phase
    ``measure``), whose rates divide by it; repetitions are counts."""
    for index, row in enumerate(rows):
        ms = row.get("ms")
        measured = row.get("phase") == "measure"
        if not _finite(ms) or ms < 0 or (measured and ms == 0):
            raise _bad(path, f"{key}[{index}].ms", ms,
                       f"a finite time {'> 0' if measured else '>= 0'} (ms)")
        check_counts(path, f"{key}[{index}]", row, ("repetition", "bytes"))
        check_config(path, f"{key}[{index}]", row)


SUMMARY_COUNTS = ("NP", "NL", "NL_before_reduction", "rounds", "peak_bytes", "lc_peak_bytes",
                  "lc_own_bytes", "tree_size", "mismatched_links")


def check_point_values(path: str | Path, summary: Mapping[str, Any],
                       rows: list[Mapping[str, Any]]) -> None:
    """The validity rules of a point (its types already checked): configuration, counts in
    range, MB finite and >= 0, times finite and positive.

    Raises:
        ResultsError: naming the file and the key.
    """
    check_config(path, "summary", summary)
    check_counts(path, "summary", summary, SUMMARY_COUNTS)
    for column in ("MB", "light_MB_dense", "light_MB_sparse"):
        mb = summary.get(column)
        if mb is not None and not (isinstance(mb, float) and math.isnan(mb)) \
                and (not _finite(mb) or mb < 0):
            raise _bad(path, f"summary.{column}", mb, "a finite size >= 0 (MB)")
    if summary.get("storage") not in (None, *STORAGES):
        raise _bad(path, "summary.storage", summary.get("storage"), f"one of {list(STORAGES)}")
    check_times(path, "rows", rows)


def check_unique(points: Iterable[tuple[str | Path, Mapping[str, Any]]]) -> None:
    """No two point files hold the same point x backend x device (x host).

    Raises:
        ResultsError: naming both files.
    """
    seen: dict[tuple, str | Path] = {}
    for path, summary in points:
        key = tuple(summary.get(k) for k in ("point", "backend", "device", "host"))
        if key in seen:
            raise ResultsError(f"{path}: summary: the point {key[1]}:{key[2]} {key[0]} again "
                               f"(first in {seen[key]}); expected one file per point")
        seen[key] = path
