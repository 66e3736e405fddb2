"""The sweep: every scenario point on every selected backend and device, written as it goes."""

from __future__ import annotations

import datetime as dt
import functools
import traceback
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable

from framework.core.config import format_amin
from framework.core.errors import BackendUnavailableError
from framework.core.geometry import SceneGeometry
from framework.core.registry import get_backend, registry, resolve_devices
from framework.core.stages import Backend, DeviceInfo
from framework.harness.environment import environment
from framework.harness.measure import measure_point
from framework.harness.results import RunDirectory, point_id
from framework.harness.runs import link_creation
from framework.harness.scenario import Point, Scenario


@dataclass(frozen=True)
class Target:
    """One backend on one device."""

    backend: str
    device: DeviceInfo


@dataclass(frozen=True)
class Job:
    point: Point
    target: Target

    @property
    def ident(self) -> str:
        return point_id(self.point.key, self.target.backend, self.target.device.name)


def _backend_names(selector: str) -> list[str]:
    if selector == "all":
        return [name for name, entry in registry().items() if entry.available]
    get_backend(selector)  # raises, naming the registered or the reason it is unavailable
    return [selector]


def expand_targets(point: Point) -> list[Target]:
    """Backends and devices a point runs on; named ones must exist (else a clear error)."""
    targets = []
    for name in _backend_names(point.backend):
        cls = get_backend(name)
        if point.device == "all" or point.backend != "all":
            devices = resolve_devices(cls, point.device)
        else:
            devices = [d for d in cls.devices() if point.device in (d.name, d.kind)]
        targets += [Target(name, device) for device in devices]
    return targets


def plan(scenario: Scenario, backends: list[str] | None = None,
         devices: list[str] | None = None) -> list[Job]:
    """Jobs of a scenario, with CLI overrides of the backend and device axes."""
    points: Iterable[Point] = scenario.points
    if backends or devices:
        configs = list(dict.fromkeys(p.config for p in points))
        points = [Point(c, b, d) for c in configs for b in (backends or ["all"])
                  for d in (devices or ["all"])]
    jobs = [Job(p, t) for p in points for t in expand_targets(p)]
    if not jobs:
        present = {name: [d.name for d in entry.devices()] for name, entry in registry().items()
                   if entry.available}
        wanted = sorted({(p.backend, p.device) for p in points})
        raise BackendUnavailableError(f"{scenario.source}: no backend and device match "
                                      f"(backend, device) {wanted}; present: {present}")
    return sorted(dict.fromkeys(jobs), key=lambda j: (j.target.backend, j.target.device.name))


def unavailable_backends() -> dict[str, str]:
    """Registered backends that failed to load, with the reason."""
    return {name: entry.error for name, entry in registry().items() if not entry.available}


def _summary(job: Job, run_id: str, scenario: Scenario, status: str, counts: Any = None,
             peak: int | None = None, mismatched: int = 0, notes: str = "",
             lc_peak: int | None = None, tree_size: int | None = None,
             queue_lengths: tuple[int, ...] = ()) -> dict[str, Any]:
    """One point's summary row (``framework.harness.results.SUMMARY_COLUMNS``); ``queue_lengths`` is
    written as ``;``-separated integers (empty where the run did not see them)."""
    c = job.point.config
    return {"run_id": run_id, "point": job.point.key, "scenario": scenario.name, "bins": c.bins,
            "a_min": c.a_min, "a_min_label": format_amin(c.a_min), "method": c.method,
            "push_down": c.push_down, "backend": job.target.backend,
            "device": job.target.device.name, "device_kind": job.target.device.kind,
            "status": status, "NP": getattr(counts, "num_patches", None),
            "NL": getattr(counts, "num_links", None),
            "NL_before_reduction": getattr(counts, "num_links_before_reduction", None),
            "MB": getattr(counts, "megabytes", None), "rounds": getattr(counts, "rounds", None),
            "peak_bytes": peak, "lc_peak_bytes": lc_peak, "tree_size": tree_size,
            "queue_lengths": ";".join(str(n) for n in queue_lengths),
            "mismatched_links": mismatched, "notes": notes}


@functools.cache
def _reference_backend() -> Backend:
    return get_backend("reference")("cpu")


class Sweep:
    """Runs jobs into a RunDirectory; a failing job is recorded as ``error`` and the sweep goes on."""

    def __init__(self, scenario: Scenario, run_dir: RunDirectory, run_id: str):
        self.scenario = scenario
        self.run_dir = run_dir
        self.run_id = run_id
        self._backends: dict[tuple[str, str], Backend] = {}
        self._reference: dict[Any, Any] = {}

    def backend(self, target: Target) -> Backend:
        key = (target.backend, target.device.name)
        if key not in self._backends:
            self._backends[key] = get_backend(target.backend)(target.device.name)
        return self._backends[key]

    def reference(self, geometry: SceneGeometry):
        if geometry.config not in self._reference:
            self._reference[geometry.config] = link_creation(
                _reference_backend(), geometry.scene, geometry.config)[1]
        return self._reference[geometry.config]

    def run_job(self, job: Job) -> dict[str, Any]:
        """Measures one job and writes its point file; returns its summary."""
        geometry = SceneGeometry.build(self.scenario.scene, job.point.config)
        check = self.scenario.measure.check and job.target.backend != "reference"
        try:
            backend = self.backend(job.target)
            backend.release_caches()  # the point's peak memory is then its own
            m = measure_point(backend, geometry, self.scenario.measure,
                              self.reference if check else None)
        except Exception as error:  # recorded, never hidden: the row says what failed
            notes = f"{type(error).__name__}: {error}\n{traceback.format_exc(limit=4)}"
            summary = _summary(job, self.run_id, self.scenario, "error", notes=notes)
            self.run_dir.write_point(job.ident, summary, [])
            return summary
        comparison = m.comparison
        if not check:
            status = "ok" if job.target.backend == "reference" else "unchecked"
        else:
            status = "ok" if comparison.ok else "mismatch"
        notes = comparison.notes if comparison else []
        if m.error:
            status, notes = "error", [m.error, *notes]
        summary = _summary(job, self.run_id, self.scenario, status, m.result.counts, m.peak_bytes,
                           comparison.mismatched_links if comparison else 0, "; ".join(notes),
                           lc_peak=m.lc_peak_bytes, tree_size=geometry.tree.size,
                           queue_lengths=m.result.counts.queue_lengths)
        base = {k: summary[k] for k in ("run_id", "point", "scenario", "bins", "a_min",
                                         "a_min_label", "method", "push_down", "backend",
                                         "device", "device_kind")}
        self.run_dir.write_point(job.ident, summary, [{**base, **row} for row in m.rows])
        return summary


def new_run_id(scenario: Scenario) -> str:
    return f"{scenario.name}-{dt.datetime.now().strftime('%Y%m%d-%H%M%S')}"


def start_or_resume(scenario: Scenario, out: Path, resume: bool, command: str) -> tuple[RunDirectory, str]:
    """Creates the run directory, or reopens it with ``resume`` (same scenario name)."""
    run_dir = RunDirectory(out)
    if resume and run_dir.manifest_path.exists():
        manifest = run_dir.manifest()
        run_dir.check_resumable()
        if manifest.get("scenario", {}).get("name") != scenario.name:
            from framework.core.errors import ResultsError
            raise ResultsError(f"{out}: holds scenario {manifest.get('scenario', {}).get('name')!r}, "
                               f"not {scenario.name!r}; cannot resume it with this scenario")
        return run_dir, manifest["run_id"]
    run_id = new_run_id(scenario)
    run_dir.create({"run_id": run_id, "command": command,
                    "scenario": {"name": scenario.name, "source": scenario.source,
                                 "description": scenario.description, "raw": scenario.raw},
                    "environment": environment(), "unavailable_backends": unavailable_backends()})
    return run_dir, run_id
