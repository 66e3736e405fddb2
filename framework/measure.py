"""The harness's measurement of one point on one backend and device.

It owns warm-up, repetitions and synchronisation; the backend's clock decides how a time is
taken (device events or host perf_counter after a sync), and every row records it. The first run
(JIT, kernel build, first allocations) is kept apart as phase ``first``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any, Callable

from framework.conformance import Comparison, HostLinkCreation, compare_link_creation
from framework.geometry import SceneGeometry
from framework.pipeline import LinkCreation, create_links
from framework.scenario import Measure
from framework.stages import Backend, Stage, StageGroup
from framework.timing import StageTimer

LINK_CREATION = str(StageGroup.LINK_CREATION)
ReferenceLookup = Callable[[SceneGeometry], HostLinkCreation]


@dataclass
class PointMeasurement:
    """Timing rows (stage, ms, mode, phase, repetition, timing) and the counts of one point."""

    rows: list[dict[str, Any]]
    result: LinkCreation
    comparison: Comparison | None
    peak_bytes: int | None


def _timed_run(backend: Backend, geometry: SceneGeometry, scene: Any, mode: str
               ) -> tuple[dict[str, float], LinkCreation]:
    clock = backend.clock()
    if mode == "staged":
        timer = StageTimer(clock)
        result = create_links(backend, geometry, timer, mode, scene=scene)
        times = timer.times()
        times[LINK_CREATION] = sum(times.values())
        return times, result
    timer = StageTimer(clock, enabled=False)
    start = clock.mark()
    result = create_links(backend, geometry, timer, mode, scene=scene)
    end = clock.mark()
    return {LINK_CREATION: clock.elapsed_ms(start, end)}, result


def _rows(times: dict[str, float], mode: str, phase: str, repetition: int, method: str
          ) -> list[dict[str, Any]]:
    return [{"mode": mode, "phase": phase, "repetition": repetition, "stage": stage, "ms": ms,
             "timing": method} for stage, ms in times.items()]


def _host(backend: Backend, result: LinkCreation) -> HostLinkCreation:
    return HostLinkCreation(links=backend.links_to_host(result.links),
                            tree=backend.tree_to_host(result.tree),
                            recoded=backend.recoded_to_host(result.recoded))


def measure_point(backend: Backend, geometry: SceneGeometry, measure: Measure,
                  reference: ReferenceLookup | None) -> PointMeasurement:
    """Uploads, runs once (phase ``first``), checks against the reference, warms up, then
    repeats each mode until ``repeats`` runs and ``min_time_s`` of measured time are done."""
    method = backend.clock().method
    backend.reset_peak_memory()
    start = time.perf_counter()
    scene = backend.upload(geometry)
    backend.synchronize()
    upload_ms = (time.perf_counter() - start) * 1e3
    start = time.perf_counter()
    backend.prepare(scene)
    backend.synchronize()
    rows = _rows({str(Stage.UPLOAD): upload_ms, str(Stage.BUILD): (time.perf_counter() - start) * 1e3},
                 "staged", "first", 0, "host_perf_counter")
    start = time.perf_counter()
    result = create_links(backend, geometry, StageTimer(backend.clock(), enabled=False),
                          "staged", scene=scene)
    backend.synchronize()
    rows += _rows({LINK_CREATION: (time.perf_counter() - start) * 1e3}, "staged", "first", 0,
                  "host_perf_counter")
    peak = backend.peak_memory_bytes()
    comparison = None
    if reference is not None:
        comparison = compare_link_creation(_host(backend, result), reference(geometry))
    for mode in measure.modes:
        for warm in range(measure.warmup):
            _timed_run(backend, geometry, scene, mode)
        repetition, spent = 0, 0.0
        while repetition < measure.repeats or spent < measure.min_time_s * 1e3:
            times, result = _timed_run(backend, geometry, scene, mode)
            rows += _rows(times, mode, "measure", repetition, method)
            spent += times[LINK_CREATION]
            repetition += 1
    return PointMeasurement(rows=rows, result=result, comparison=comparison, peak_bytes=peak)
