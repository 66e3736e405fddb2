"""The sweep: every scenario point on every selected backend and device, written as it goes."""

from __future__ import annotations

import dataclasses
import datetime as dt
import platform
import traceback
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from framework.core.config import format_amin
from framework.core.errors import BackendUnavailableError, ConfigError, ResultsError
from framework.core.geometry import SceneGeometry
from framework.core.registry import get_backend, registry, resolve_devices
from framework.core import probe
from framework.core.stages import Backend, DeviceInfo, target_label
from framework.harness.measure import device_state
from framework.harness.gate.conformance import HostLinkCreation
from framework.harness.measure.environment import environment
from framework.harness.measure.point import PointMeasurement, measure_point
from framework.harness.gate.reference_cache import REFERENCE
from framework.harness.sweep.resolved import (
    added_points,
    differences,
    digest_of,
    only_points_added,
    resolved_scenario,
)
from framework.harness.results.directory import RunDirectory, point_id, safe_name
from framework.harness.sweep.scenario import Point, Scenario


@dataclass(frozen=True)
class Target:
    """One backend on one device."""

    backend: str
    device: DeviceInfo


@dataclass(frozen=True)
class Job:
    """One point on one target; ``host`` names the host that must run it where a run spans
    several hosts (``harness.cluster.driver``), and is then part of its point file's name."""

    point: Point
    target: Target
    host: str | None = None

    @property
    def ident(self) -> str:
        return point_id(self.point.key, self.target.backend, self.target.device.name, self.host)


@dataclass(frozen=True)
class PointRecord:
    """One measured job, as its point file will hold it (``RunDirectory.write_point``).

    Attributes:
        ident: the point file's name (``Job.ident``).
        summary: its summary row (``SUMMARY_COLUMNS``); rows: its timing rows.
        settings: the measure settings; state: the device state before and after it.
    """

    ident: str
    summary: dict[str, Any]
    rows: list[dict[str, Any]]
    settings: dict[str, Any]
    state: dict[str, Any]


def _backend_names(selector: str) -> list[str]:
    if selector == "all":
        return [name for name, entry in registry().items() if entry.available]
    get_backend(selector)  # raises, naming the registered or the reason it is unavailable
    return [selector]


def _matching(cls: type[Backend], point: Point) -> list[DeviceInfo]:
    """The present devices of ``cls`` that a point of ``backend: all`` selects by its device
    (``all``, a kind or a name), before any probe."""
    return [d for d in cls.devices() if point.device in ("all", d.name, d.kind)]


def expand_targets(point: Point) -> list[Target]:
    """Backends and devices a point runs on. A backend or device the point names must exist and
    pass its probe (else a clear error); ``backend: all`` with ``device: all`` or a kind leaves
    out the devices whose probe failed (``left_out`` says which, and why).

    Raises:
        BackendUnavailableError: a named backend or device is absent.
        DeviceUnusableError: every device a named backend or device selects failed its probe.
    """
    targets = []
    for name in _backend_names(point.backend):
        cls = get_backend(name)
        if point.backend != "all":
            devices = resolve_devices(cls, point.device)
        elif point.device in ("all", "cpu", "gpu"):
            devices = probe.usable(cls, _matching(cls, point))
        else:
            devices = probe.require(cls, _matching(cls, point))
        targets += [Target(name, device) for device in devices]
    return targets


def left_out(points: list[Point]) -> dict[str, str]:
    """The devices that ``all`` or a kind would have put in these points but whose probe failed:
    ``backend:device`` label -> the cause in one line, each device once."""
    causes: dict[str, str] = {}
    for point in points:
        if point.backend != "all" or point.device not in ("all", "cpu", "gpu"):
            continue  # a named backend or device that fails is an error (expand_targets)
        for name in _backend_names("all"):
            cls = get_backend(name)
            for device, cause in probe.rejected(cls, _matching(cls, point)).items():
                causes.setdefault(target_label(name, device), cause)
    return causes


def planned_points(scenario: Scenario, backends: list[str] | None = None,
                   devices: list[str] | None = None) -> list[Point]:
    """The scenario's points, with the command line's overrides of the backend and device axes:
    an override replaces its own axis only (``--device gpu`` keeps the scenario's backends)."""
    points = list(scenario.points)
    if backends or devices:
        points = list(dict.fromkeys(Point(p.config, b, d, p.scene) for p in points
                                    for b in (backends or [p.backend])
                                    for d in (devices or [p.device])))
    return points


def check_point_names(scenario: Scenario, points: list[Point]) -> None:
    """Refuses two configurations whose point names are one (A_min values that print alike,
    ``1.234567e-4`` and ``1.234568e-4``): their point files would be one file.

    Raises:
        ConfigError: naming the scenario file and both values.
    """
    seen: dict[str, Any] = {}
    for point in points:
        other = seen.setdefault(point.key, point.config)
        if other != point.config:
            raise ConfigError(scenario.source, "axes.a_min", f"{other.a_min!r} and "
                              f"{point.config.a_min!r} (both named {point.key})",
                              "values whose point names differ (at most 6 significant digits "
                              "are kept, and 1/N within 1e-9)")


def sweep_jobs(scenario: Scenario, backends: list[str] | None = None,
         devices: list[str] | None = None) -> list[Job]:
    """Jobs of a scenario, with CLI overrides of the backend and device axes. A device that
    two selectors match (``device: [cpu, opencl:pocl]``) is one job, not two.

    Raises:
        ConfigError: two configurations with one point name (``check_point_names``).
        BackendUnavailableError: no backend and device match.
    """
    points = planned_points(scenario, backends, devices)
    check_point_names(scenario, points)
    jobs = [Job(p, t) for p in points for t in expand_targets(p)]
    if not jobs:
        present = {name: [d.name for d in probe.usable(entry.cls, entry.devices())]
                   for name, entry in registry().items() if entry.available}
        wanted = sorted({(p.backend, p.device) for p in points})
        unusable = "".join(f"; {label} cannot be used: {cause}"
                           for label, cause in left_out(points).items())
        raise BackendUnavailableError(f"{scenario.source}: no backend and device match "
                                      f"(backend, device) {wanted}; present: {present}{unusable}")
    unique = {job.ident: job for job in reversed(jobs)}  # the first selector's job is kept
    return sorted(unique.values(), key=lambda j: (j.target.backend, j.target.device.name))


def selected_backends(points: list[Point]) -> list[str] | None:
    """The registered backends ``points`` select by name, or None where one selects ``all``:
    what a run imports, probes and records (another backend's library is never touched)."""
    names = {p.backend for p in points}
    return None if "all" in names else sorted(names & set(registry()))


def unavailable_backends(names: list[str] | None = None) -> dict[str, str]:
    """Registered backends (of ``names``; None: all) that failed to load, with the reason."""
    return {name: entry.error for name, entry in registry().items()
            if (names is None or name in names) and not entry.available}


def _summary(job: Job, run_id: str, scenario: Scenario, status: str, counts: Any = None,
             peak: int | None = None, mismatched: int = 0, notes: str = "",
             lc_peak: int | None = None, lc_own: int | None = None,
             tree_size: int | None = None,
             queue_lengths: tuple[int, ...] = (), gates: str = "",
             throttled: bool | None = None, light_mb: dict | None = None) -> dict[str, Any]:
    """One point's summary row (``framework.harness.results.directory.SUMMARY_COLUMNS``); ``queue_lengths`` is
    written as ``;``-separated integers (empty where the run did not see them), ``gates`` as
    ``<gate>=ok|mismatch`` per gate, ``;``-separated (empty where unchecked); ``light_mb`` the
    light state's MiB in each storage (``PointMeasurement.light_megabytes``)."""
    c, scene = job.point.config, scenario.scene_of(job.point)
    return {"run_id": run_id, "point": job.point.key, "scenario": scenario.name,
            "scene": job.point.scene or Path(scene.source).stem, "faces": len(scene.faces),
            "bins": c.bins,
            "a_min": c.a_min, "a_min_label": format_amin(c.a_min), "method": c.method,
            "push_down": c.push_down, "storage": c.storage, "backend": job.target.backend,
            "device": job.target.device.name, "device_kind": job.target.device.kind,
            "light_MB_dense": (light_mb or {}).get("dense"),
            "light_MB_sparse": (light_mb or {}).get("sparse"), "status": status,
            "NP": getattr(counts, "num_patches", None),
            "NL": getattr(counts, "num_links", None),
            "NL_before_reduction": getattr(counts, "num_links_before_reduction", None),
            "MB": getattr(counts, "megabytes", None), "rounds": getattr(counts, "rounds", None),
            "peak_bytes": peak, "lc_peak_bytes": lc_peak, "lc_own_bytes": lc_own,
            "tree_size": tree_size,
            "queue_lengths": ";".join(str(n) for n in queue_lengths),
            "mismatched_links": mismatched, "notes": notes, "gates": gates,
            "cache": scenario.measure.cache, "throttled": throttled, "host": platform.node(),
            "ran_on": None}


class Sweep:
    """Runs jobs into a RunDirectory; a failing job is recorded as ``error`` and the sweep goes on.

    ``measure_job`` (where the device is: this process, or a cluster's worker) and ``write``
    (where the run directory is) are the two halves of ``run_job``, so a point measures the same
    wherever it runs; a worker's Sweep has no run directory (``run_dir`` None).
    """

    def __init__(self, scenario: Scenario, run_dir: RunDirectory | None, run_id: str):
        self.scenario = scenario
        self.run_dir = run_dir
        self.run_id = run_id
        self._backends: dict[tuple[str, str], Backend] = {}

    def backend(self, target: Target) -> Backend:
        key = (target.backend, target.device.name)
        if key not in self._backends:
            self._backends[key] = get_backend(target.backend)(target.device.name)
        return self._backends[key]

    def reference(self, geometry: SceneGeometry) -> HostLinkCreation:
        """The reference's link creation for ``geometry`` (``reference_cache``)."""
        return REFERENCE.links(geometry)

    def failed(self, job: Job, error: BaseException, before: dict[str, Any] | None = None,
               trace: str | None = None) -> PointRecord:
        """The ``error`` record of a job whose measurement raised ``error`` (``trace``: its
        traceback, default the one being handled)."""
        trace = traceback.format_exc(limit=4) if trace is None else trace
        notes = f"{type(error).__name__}: {error}\n{trace}"
        summary = _summary(job, self.run_id, self.scenario, "error", notes=notes)
        return PointRecord(job.ident, summary, [], self._settings,
                           {"before": before, "after": device_state.sample(job.target.device)})

    def run_job(self, job: Job) -> dict[str, Any]:
        """Measures one job and writes its point file (with the device state before and after
        it); returns its summary."""
        return self.write(self.measure_job(job))

    def write(self, record: PointRecord) -> dict[str, Any]:
        """Writes a measured job's point file (atomically, never overwriting); returns its
        summary."""
        self.run_dir.write_point(record.ident, record.summary, record.rows, record.settings,
                                 record.state)
        return record.summary

    def measure_job(self, job: Job) -> PointRecord:
        """Measures one job (on this process's device), with the device state before and
        after it; an exception of the measurement is an ``error`` record."""
        geometry = SceneGeometry.build(self.scenario.scene_of(job.point), job.point.config)
        # The reference is the definition, except its sparse light: gated against its dense.
        check = self.scenario.measure.check and (job.target.backend != "reference"
                                                 or job.point.config.storage != "dense")
        before = device_state.sample(job.target.device)
        try:
            backend = self.backend(job.target)
            backend.release_caches()  # the point's peak memory is then its own
            m = measure_point(backend, geometry, self.scenario.measure,
                              self.reference if check else None)
        except Exception as error:  # recorded, never hidden: the row says what failed
            return self.failed(job, error, before)
        state = {"before": before, "after": device_state.sample(job.target.device)}
        summary = _summary(job, self.run_id, self.scenario, _status(job, m, check),
                           m.result.counts, m.peak_bytes,
                           m.comparison.mismatched_links if m.comparison else 0,
                           "; ".join(_notes(m)), lc_peak=m.lc_peak_bytes, lc_own=m.lc_own_bytes,
                           tree_size=geometry.tree.size,
                           queue_lengths=m.result.counts.queue_lengths,
                           gates=";".join(f"{name}={'ok' if gate.ok else 'mismatch'}"
                                          for name, gate in m.gates.items()),
                           throttled=device_state.throttled(state["before"], state["after"]),
                           light_mb=m.light_megabytes)
        base = {k: summary[k] for k in ("run_id", "point", "scenario", "bins", "a_min",
                                         "a_min_label", "method", "push_down", "backend",
                                         "device", "device_kind", "host")}
        return PointRecord(job.ident, summary, [{**base, **row} for row in m.rows],
                           self._settings, state)

    @property
    def _settings(self) -> dict[str, Any]:
        measure = dataclasses.asdict(self.scenario.measure)
        return {**measure, "modes": list(measure["modes"])}


def _status(job: Job, m: PointMeasurement, check: bool) -> str:
    """``error`` (the light failed), ``mismatch`` (any gate failed), ``ok`` or ``unchecked``."""
    if m.error:
        return "error"
    if not check:
        return "ok" if job.target.backend == "reference" else "unchecked"
    return "ok" if m.comparison.ok else "mismatch"


def _notes(m: PointMeasurement) -> list[str]:
    gate_notes = m.comparison.notes if m.comparison else []
    return [*([m.error] if m.error else []), *gate_notes, *m.notes]


def new_run_id(scenario: Scenario) -> str:
    """``<safe name>-<local date and time>``: the scenario's name as one path component
    (``results.safe_name``), so that the default run directory stays inside ``results/``."""
    return f"{safe_name(scenario.name)}-{dt.datetime.now().strftime('%Y%m%d-%H%M%S')}"


def start_or_resume(scenario: Scenario, out: Path, resume: bool, command: str,
                    points: list[Point] | None = None, add_points: bool = False,
                    run_id: str | None = None,
                    hosts: dict[str, Any] | None = None) -> tuple[RunDirectory, str, list[str]]:
    """Creates the run directory, or reopens it with ``resume``.

    A resume must be of the same resolved scenario (``harness.sweep.resolved``): any change is
    refused, naming it, before a file is touched; with ``add_points`` the scenario may add
    points (and change measure settings, which every point file records), and the manifest
    records the amendment. Point files that cannot be read back are set aside and measured
    again.

    Args:
        points: the planned points (``planned_points``; default: the scenario's own).
        run_id: the new run's id (default: ``new_run_id``), e.g. the one the default ``out``
            was named after.
        hosts: a cluster run's hosts: ``{"environment": {host: environment}, "unavailable":
            {backend: reason}}`` (``harness.cluster.driver``), recorded as the manifest's ``hosts``
            (and, for one host, as its ``environment``); None: this machine's.
    Returns:
        (run directory, run id, one message per thing the resume did).
    Raises:
        ResultsError: not resumable (another schema, another or changed scenario), or another
            process writes the run directory (naming it).
    """
    run_dir = RunDirectory(out)
    resolved = resolved_scenario(scenario, scenario.points if points is None else points)
    if resume and run_dir.manifest_path.exists():
        run_dir.lock()  # before anything is read: a second writer is refused, naming the first
        manifest = run_dir.manifest()
        run_dir.check_resumable()
        messages = _check_resume(run_dir, manifest, resolved, command, add_points)
        return run_dir, manifest["run_id"], messages + run_dir.set_aside_corrupt()
    run_id = run_id or new_run_id(scenario)
    where = _where(hosts, selected_backends(scenario.points if points is None else points))
    run_dir.create({"run_id": run_id, "command": command,
                    "scenario": {"name": scenario.name, "source": scenario.source,
                                 "description": scenario.description, "raw": scenario.raw},
                    "resolved": resolved, "resolved_digest": digest_of(resolved), **where})
    return run_dir, run_id, []


def _where(hosts: dict[str, Any] | None, names: list[str] | None) -> dict[str, Any]:
    """The manifest's ``environment`` and ``unavailable_backends`` of the backends ``names``
    (None: all; and a cluster run's ``hosts``, one environment per host; its ``environment`` is
    the one host's, or the driver's where there are several)."""
    if hosts is None:
        return {"environment": environment(names),
                "unavailable_backends": unavailable_backends(names)}
    per_host = hosts["environment"]
    only = next(iter(per_host.values())) if len(per_host) == 1 else environment(names)
    pools = {"pools": hosts["pools"]} if hosts.get("pools") else {}
    return {"environment": only, "unavailable_backends": hosts["unavailable"],
            "hosts": per_host, **pools}


def _check_resume(run_dir: RunDirectory, manifest: dict[str, Any], resolved: dict[str, Any],
                  command: str, add_points: bool) -> list[str]:
    """Refuses a resume whose resolved scenario differs from the run's (see start_or_resume)."""
    stored = manifest.get("resolved") or {}
    amendments = manifest.get("amendments") or []
    current = amendments[-1]["resolved"] if amendments else stored
    if digest_of(resolved) == digest_of(current):
        return []
    changes = differences(current, resolved)
    if not (add_points and only_points_added(current, resolved)):
        hint = " (--add-points accepts added points)" if only_points_added(current, resolved) else ""
        raise ResultsError(f"{run_dir.path}: the scenario differs from the run's, refusing to "
                           f"resume: {'; '.join(changes)}{hint}")
    amendment = {"date": dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds"),
                 "command": command, "resolved": resolved, "resolved_digest": digest_of(resolved),
                 "added": added_points(current, resolved)}
    run_dir.update_manifest({**manifest, "amendments": [*amendments, amendment]})
    return [f"added to the run: {'; '.join(changes)}"]
