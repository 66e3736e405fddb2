"""Reading measurements for reports: a run directory or a pytest-benchmark JSON file.

Both become one ``Measurements``: the tidy timing rows and per-point summaries of
``framework.harness.results.directory``, metadata for report headers, and what is missing or failed.

A run measured on several hosts (``linkbench run --cluster``) names each device with its host
(``cuda:0@gpu-a``, ``host_labelled``), so that every table, chart and comparison keeps the hosts
apart; ``by_card`` splits it into one part per card. A one-host run reads as it always has.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pandas as pd

from framework.core.config import LinkConfig
from framework.core.errors import ConfigError, ResultsError
from framework.core.safe_read import load_json
from framework.core.stages import key_label, target_label
from framework.harness.measure.device_state import describe
from framework.harness.results.directory import ROW_COLUMNS, SUMMARY_COLUMNS, RunDirectory
from framework.harness.sweep.scenario import Point, expand_axes
from framework.harness.sweep.scenes import scene_names
from framework.harness.results.schema import (
    INT,
    NUMBER,
    TEXT,
    ListOf,
    MappingOf,
    Nullable,
    check,
    check_point_values,
)
from framework.report.compare_context import run_context

HOST_MARK = "@"  # cuda:0@gpu-a: the device cuda:0 of host gpu-a
BENCHMARK_EXTRA = MappingOf(known={
    "point": TEXT, "bins": INT, "a_min": NUMBER, "a_min_label": TEXT, "method": TEXT,
    "push_down": INT, "backend": TEXT, "device": TEXT, "device_kind": Nullable(TEXT),
    "mode": TEXT, "timing": TEXT, "stage_ms": MappingOf(ListOf(NUMBER)), "NP": Nullable(INT),
    "NL": Nullable(INT), "NL_before_reduction": Nullable(INT), "MB": Nullable(NUMBER),
    "rounds": Nullable(INT), "peak_bytes": Nullable(INT), "status": TEXT,
    "mismatched_links": Nullable(INT)})
BENCHMARK_DOCUMENT = MappingOf(known={
    "machine_info": Nullable(MappingOf(known={"node": Nullable(TEXT),
                                              "python_version": Nullable(TEXT),
                                              "cpu": Nullable(MappingOf())})),
    "commit_info": Nullable(MappingOf(known={"id": Nullable(TEXT)})),
    "datetime": Nullable(TEXT), "version": Nullable(TEXT)})
BENCHMARK_KEYS = ("point", "bins", "a_min", "a_min_label", "method", "push_down", "backend",
                  "device", "device_kind", "mode", "timing", "stage_ms", "NP", "NL",
                  "NL_before_reduction", "MB", "rounds", "peak_bytes", "status")


@dataclass
class Measurements:
    """What a report is made of.

    Attributes:
        source: the run directory or JSON file read.
        meta: run id, date, command, machine, versions, commit, measure settings (strings).
        rows: tidy timing rows (``framework.harness.results.directory.ROW_COLUMNS``).
        summaries: one row per point x backend x device (``SUMMARY_COLUMNS``).
        missing: planned point x backend x device that have no point file (interrupted run).
        context: what a fair comparison needs to match (``compare_context.run_context``).
    """

    source: Path
    meta: dict[str, Any]
    rows: pd.DataFrame
    summaries: pd.DataFrame
    missing: list[str] = field(default_factory=list)
    context: dict[str, Any] = field(default_factory=dict)

    @property
    def failed(self) -> pd.DataFrame:
        """Summaries whose status is ``error`` or ``mismatch``."""
        return self.summaries[self.summaries["status"].isin(["error", "mismatch"])]

    @property
    def throttled(self) -> pd.DataFrame:
        """Summaries of points during which the GPU was throttled."""
        flags = self.summaries["throttled"] if "throttled" in self.summaries else None
        if flags is None:
            return self.summaries.iloc[0:0]
        return self.summaries[flags.fillna(False).astype(bool)]


def load(source: str | Path) -> Measurements:
    """Reads a run directory or a pytest-benchmark JSON file (``--benchmark-json``).

    Raises:
        ResultsError: the source is missing or malformed, naming the file and what is wrong.
    """
    path = Path(source)
    if path.is_dir():
        return load_run(path)
    if path.is_file():
        return load_benchmark_json(path)
    raise ResultsError(f"{path}: no such run directory or pytest-benchmark JSON file")


def input_files(source: str | Path) -> list[Path]:
    """What ``load(source)`` reads, and what belongs to it: a run directory's manifest,
    points and tables, or the JSON file itself (outputs must be none of them)."""
    path = Path(source)
    if path.is_dir():
        return [path / name for name in ("manifest.json", "points", "results.csv",
                                         "summary.csv", "results.json")]
    return [path]


def several_hosts(summaries: pd.DataFrame) -> bool:
    """Whether more than one host measured these summaries (``host``, schema 5)."""
    return "host" in summaries and summaries["host"].dropna().nunique() > 1


def host_labelled(summaries: pd.DataFrame, rows: pd.DataFrame) -> tuple[pd.DataFrame, pd.DataFrame]:
    """(summaries, rows) with each ``device`` named ``<device>@<host>`` where several hosts
    measured them; as they are otherwise."""
    if not several_hosts(summaries):
        return summaries, rows

    def label(frame: pd.DataFrame) -> pd.DataFrame:
        frame = frame.copy()
        known = frame["host"].notna()
        frame.loc[known, "device"] = frame.loc[known, "device"] + HOST_MARK + frame.loc[known, "host"]
        return frame
    return label(summaries), label(rows)


def _hosts(manifest: dict[str, Any]) -> dict[str, dict[str, Any]]:
    """The environment of each host of a cluster run over several hosts (else empty)."""
    hosts = manifest.get("hosts") or {}
    return hosts if len(hosts) > 1 else {}


def _machine(environment: dict[str, Any]) -> str:
    return (f"{environment.get('host', '?')}: {environment.get('cpu', '?')}, "
            f"{environment.get('cpu_count', '?')} cores, {environment.get('platform', '?')}")


def _versions(environment: dict[str, Any]) -> str:
    packages = environment.get("packages", {}) or {}
    listed = ", ".join(f"{name} {version}" for name, version in packages.items() if version)
    return f"Python {environment.get('python', '?')}, {listed}"


def _devices(environment: dict[str, Any]) -> str:
    found = []
    for name, entry in (environment.get("backends") or {}).items():
        for device in entry.get("devices", []) if isinstance(entry, dict) else []:
            what = device.get("description") or device.get("kind")
            found.append(f"{name} on {device.get('name')} ({what})")
    return "; ".join(found) or "-"


def run_measure(manifest: dict[str, Any]) -> Any:
    """The run's measure settings: resolved (every default filled in) where the manifest has
    them, else as the scenario wrote them; ``varies per point`` after an amendment."""
    if manifest.get("amendments"):
        return "varies per point (see the point files' measure)"
    resolved = manifest.get("resolved") or {}
    if "measure" in resolved:
        return resolved["measure"]
    return ((manifest.get("scenario") or {}).get("raw") or {}).get("measure", {})


def _states(points: list, several: bool = False) -> dict[str, dict[str, Any]]:
    """backend:device (``device@host`` with ``several`` hosts) -> the device state of its
    first point that has one."""
    states: dict[str, dict[str, Any]] = {}
    for point in points:
        host = point.summary.get("host")
        where = f"{HOST_MARK}{host}" if several and host else ""
        key = f"{point.summary['backend']}:{point.summary['device']}{where}"
        if point.state and key not in states:
            states[key] = point.state
    return states


def _busiest_load(points: list) -> float | None:
    """The highest 1-minute load average seen before or after any point (None: not read)."""
    loads = [state["cpu"]["loadavg"][0] for point in points if point.state
             for state in point.state.values()
             if isinstance(state, dict) and (state.get("cpu") or {}).get("loadavg")]
    return max(loads) if loads else None


def _clock_state(states: dict[str, dict[str, Any]]) -> str:
    return "; ".join(f"{key_label(key)}: {describe(state.get('before'))}"
                     for key, state in states.items()) or "not recorded (a run older than schema 4)"


def _switches(environment: dict[str, Any]) -> str:
    """The kernel switches a run was made with, ``VARIABLE=value`` (``-``: none set)."""
    chosen = environment.get("switches") or {}
    return ", ".join(f"{name}={value}" for name, value in sorted(chosen.items())) or "-"


def run_meta(manifest: dict[str, Any]) -> dict[str, Any]:
    """Report-header metadata from a run manifest."""
    environment = manifest.get("environment", {}) or {}
    scenario = manifest.get("scenario", {}) or {}
    measure = run_measure(manifest)
    hosts = _hosts(manifest)
    machine = "; ".join(_machine(env) for env in hosts.values()) if hosts else _machine(environment)
    devices = "; ".join(f"{name}: {_devices(env)}" for name, env in hosts.items()) if hosts \
        else _devices(environment)
    return {"run_id": manifest.get("run_id", "?"), "date": environment.get("date", "?"),
            "command": manifest.get("command", "?"), "machine": machine,
            "versions": _versions(environment), "commit": environment.get("commit") or "-",
            "switches": _switches(environment), "devices": devices, "scenario": scenario.get("name", "?"),
            "measure": json.dumps(measure), "kind": "run directory"}


def planned_keys(manifest: dict[str, Any], source: str) -> list[str]:
    """Point keys the manifest's scenario expands to (the same expansion as ``linkbench run``).

    Raises:
        ResultsError: the manifest's scenario axes are malformed.
    """
    raw = (manifest.get("scenario") or {}).get("raw") or {}
    try:
        combos = expand_axes(raw, source)
    except ConfigError as error:
        raise ResultsError(f"{source}: scenario.raw: {error}") from None
    configs = {LinkConfig(c["bins"], c["a_min"], c["method"], c["push_down"], c["storage"])
               for c in combos}
    return sorted({Point(config, "all", "all", scene).key for config in configs
                   for scene in scene_names(raw)})


def _missing(manifest: dict[str, Any], summaries: pd.DataFrame, source: str) -> list[str]:
    keys = planned_keys(manifest, source)
    missing = []
    for (backend, device), done in summaries.groupby(["backend", "device"])["point"]:
        missing += [f"{target_label(backend, device)} {key}" for key in keys if key not in set(done)]
    return missing


def load_run(path: Path) -> Measurements:
    """Reads a run directory, finished or interrupted.

    Raises:
        ResultsError: no manifest, another schema version, a malformed point file, or no
            finished point at all.
    """
    run = RunDirectory(path)
    run.check_layout()
    manifest = run.manifest()
    if not (path / "points").is_dir():
        raise ResultsError(f"{path}: no points/ directory; not a linkbench run directory")
    points = run.point_files()
    rows, summaries = run.read_points()
    if summaries.empty:
        raise ResultsError(f"{path / 'points'}: no finished point yet; nothing to report")
    several = several_hosts(summaries)
    summaries, rows = host_labelled(summaries, rows)
    states = _states(points, several)
    meta = {**run_meta(manifest), "state": _clock_state(states)}
    environment = manifest.get("environment") or {}
    if several:
        environment = {**environment, "hosts": manifest.get("hosts") or {}}
    context = run_context(environment, run_measure(manifest), rows, states)
    context["busiest_load"] = _busiest_load(points)
    return Measurements(source=path, meta=meta, rows=rows, summaries=summaries,
                        missing=_missing(manifest, summaries, str(run.manifest_path)),
                        context=context)


def by_card(m: Measurements) -> list[tuple[str, Measurements]]:
    """``m`` split into one part per card (``context["cards"]``), each titled with the card and
    the hosts that have it, where several hosts measured it; else ``[("", m)]``.

    Returns:
        (title, the measurements of that card's backend x device pairs), by title.
    """
    if not several_hosts(m.summaries):
        return [("", m)]
    cards = (m.context or {}).get("cards") or {}
    targets = m.summaries[["backend", "device"]].drop_duplicates().itertuples(index=False)
    groups: dict[str, set[tuple[str, str]]] = {}
    for backend, device in targets:
        groups.setdefault(cards.get(f"{backend}:{device}", "?"), set()).add((backend, device))
    parts = []
    for card, pairs in sorted(groups.items()):
        hosts = sorted({device.partition(HOST_MARK)[2] for _, device in pairs} - {""})
        part = Measurements(source=m.source, meta=m.meta, rows=_of_pairs(m.rows, pairs),
                            summaries=_of_pairs(m.summaries, pairs), missing=m.missing,
                            context=m.context)
        parts.append((f"{card} ({', '.join(hosts)})" if hosts else card, part))
    return parts


def _of_pairs(frame: pd.DataFrame, pairs: set[tuple[str, str]]) -> pd.DataFrame:
    """The rows of ``frame`` whose (backend, device) is one of ``pairs``."""
    return frame[[pair in pairs for pair in zip(frame["backend"], frame["device"])]]


def _read_json(path: Path) -> dict[str, Any]:
    try:
        document = load_json(path, "pytest-benchmark JSON")
    except FileNotFoundError:
        raise ResultsError(f"{path}: no such run directory or pytest-benchmark JSON file") from None
    if not isinstance(document, dict) or not isinstance(document.get("benchmarks"), list):
        raise ResultsError(f"{path}: no 'benchmarks' list; expected a run directory or the "
                           "JSON of pytest --benchmark-json")
    check(path, "", document, BENCHMARK_DOCUMENT)
    return document


def _benchmark_rows(path: Path, index: int, bench: Any) -> tuple[dict[str, Any], list[dict]]:
    where = f"benchmarks[{index}]"
    extra = bench.get("extra_info") if isinstance(bench, dict) else None
    if not isinstance(extra, dict):
        raise ResultsError(f"{path}: {where}: no extra_info mapping; not a linkbench benchmark "
                           "(tests/benchmarks writes it)")
    absent = [key for key in BENCHMARK_KEYS if key not in extra]
    if absent:
        raise ResultsError(f"{path}: {where} ({str(bench.get('name', '?'))[:60]}): extra_info "
                           f"lacks {absent}")
    check(path, f"{where}.extra_info", extra, BENCHMARK_EXTRA)
    base = {k: extra[k] for k in ROW_COLUMNS if k in extra}
    base.update(run_id=path.stem, scenario="pytest-benchmark", phase="measure", bytes=None)
    rows = [{**base, "stage": stage, "ms": ms, "repetition": rep}
            for stage, samples in extra["stage_ms"].items() for rep, ms in enumerate(samples)]
    summary = {k: extra.get(k) for k in SUMMARY_COLUMNS}
    summary.update(run_id=path.stem, scenario="pytest-benchmark", notes="",
                   mismatched_links=extra.get("mismatched_links", 0))
    check_point_values(path, summary, rows)
    return summary, rows


def load_benchmark_json(path: Path) -> Measurements:
    """Reads the JSON of ``pytest tests/benchmarks --benchmark-json FILE``.

    Each benchmark's ``extra_info`` carries its point, counts and the harness-clock times of
    every stage per round (``stage_ms``); these become the usual tidy rows.

    Raises:
        ResultsError: not such a file, or a benchmark without linkbench's extra_info.
    """
    document = _read_json(path)
    summaries: dict[tuple, dict[str, Any]] = {}
    rows: list[dict[str, Any]] = []
    measured: set[tuple] = set()
    for index, bench in enumerate(document["benchmarks"]):
        summary, bench_rows = _benchmark_rows(path, index, bench)
        key = (summary["point"], summary["backend"], summary["device"])
        mode = bench["extra_info"]["mode"]
        if (*key, mode) in measured:
            raise ResultsError(f"{path}: benchmarks[{index}]: the point {key[1]}:{key[2]} "
                               f"{key[0]} {mode} again; expected each benchmark once")
        measured.add((*key, mode))
        summaries.setdefault(key, summary)
        rows += bench_rows
    if not rows:
        raise ResultsError(f"{path}: no benchmark rows (was the suite skipped? run it with "
                           "--benchmark-only)")
    machine = document.get("machine_info", {}) or {}
    commit = document.get("commit_info", {}) or {}
    meta = {"run_id": path.stem, "date": document.get("datetime", "?"),
            "command": "pytest tests/benchmarks --benchmark-only --benchmark-json " + path.name,
            "machine": f"{machine.get('node', '?')}: "
                       f"{(machine.get('cpu') or {}).get('brand_raw', '?')}",
            "versions": f"Python {machine.get('python_version', '?')}, pytest-benchmark "
                        f"{document.get('version', '?')}",
            "commit": commit.get("id", "-"), "devices": "-", "scenario": "pytest-benchmark",
            "measure": "pytest-benchmark rounds", "kind": "pytest-benchmark JSON", "state": "-"}
    frame = pd.DataFrame(rows, columns=list(ROW_COLUMNS))
    context = run_context({"commit": commit.get("id")}, "pytest-benchmark rounds", frame, {})
    return Measurements(source=path, meta=meta, rows=frame,
                        summaries=pd.DataFrame(list(summaries.values()),
                                               columns=list(SUMMARY_COLUMNS)), context=context)
