"""The harness's measurement of one point on one backend and device.

It owns warm-up, repetitions and synchronisation; the backend's clock decides how a time is
taken (device events or host perf_counter after a sync), and every row records it. The first run
(JIT, kernel build, first allocations) is kept apart as phase ``first``. Repetitions go on until
``measure.repeats`` runs, ``measure.min_time_s`` of measured time and, where asked, the noise
target ``measure.noise`` (relative IQR of the total) are reached, or ``measure.max_repeats``.
After link creation, ``measure.bounces > 0`` adds the light half (``framework.harness.measure_light``).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace
from typing import Any, Callable

from framework.core.geometry import SceneGeometry
from framework.core.stages import Backend, Stage, StageGroup
from framework.core.timing import StageTimer
from framework.flow.pipeline import LinkCreation, create_links
from framework.harness import measure_light
from framework.harness.conformance import Comparison, HostLinkCreation, compare_link_creation
from framework.harness.repetition import HOST_TIMING, LINK_CREATION, Row, repeat, rows_of
from framework.harness.scenario import Measure

ReferenceLookup = Callable[[SceneGeometry], HostLinkCreation]


@dataclass
class PointMeasurement:
    """Timing rows (mode, phase, repetition, stage, ms, timing, bytes) and the counts of one
    point; ``comparison`` holds the link and light gates (None when unchecked); ``error`` says
    why the light half failed (its link-creation rows are kept)."""

    rows: list[Row]
    result: LinkCreation
    comparison: Comparison | None
    peak_bytes: int | None
    error: str | None = None
    lc_peak_bytes: int | None = None


def run_link_creation(backend: Backend, geometry: SceneGeometry, scene: Any, mode: str
                      ) -> tuple[dict[str, float], LinkCreation]:
    """One timed link creation on an uploaded ``scene``: the harness's unit of measurement.

    Returns:
        (stage -> ms, with the total as ``link_creation``; the result). ``staged`` and
        ``refinement`` time every stage or fused group (their sum is the total); ``fast`` times
        the whole with two marks only.
    """
    clock = backend.clock()
    if mode != "fast":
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


def host_copies(backend: Backend, result: LinkCreation) -> HostLinkCreation:
    """Host copies of a link-creation result (links, tree, recoded links), for the gates."""
    return HostLinkCreation(links=backend.links_to_host(result.links),
                            tree=backend.tree_to_host(result.tree),
                            recoded=backend.recoded_to_host(result.recoded))


def _host_ms(work: Callable[[], Any], backend: Backend) -> tuple[float, Any]:
    start = time.perf_counter()
    value = work()
    backend.synchronize()
    return (time.perf_counter() - start) * 1e3, value


def _first_run(backend: Backend, geometry: SceneGeometry) -> tuple[list[Row], Any, LinkCreation]:
    """Upload, build and the first link creation, each on the host clock (phase ``first``)."""
    upload_ms, scene = _host_ms(lambda: backend.upload(geometry), backend)
    build_ms, _ = _host_ms(lambda: backend.prepare(scene), backend)
    untimed = StageTimer(backend.clock(), enabled=False)
    first_ms, result = _host_ms(
        lambda: create_links(backend, geometry, untimed, "staged", scene=scene), backend)
    times = {str(Stage.UPLOAD): upload_ms, str(Stage.BUILD): build_ms, LINK_CREATION: first_ms}
    return rows_of(times, "staged", "first", 0, HOST_TIMING), scene, result


def _measure_mode(backend: Backend, geometry: SceneGeometry, scene: Any, measure: Measure,
                  mode: str) -> tuple[list[Row], LinkCreation]:
    """Warm-up then repetitions of one mode; rows carry the backend's bytes where known."""
    for _ in range(measure.warmup):
        run_link_creation(backend, geometry, scene, mode)
    results: list[LinkCreation] = []  # only the last: earlier ones' device memory is freed

    def once() -> dict[str, float]:
        times, result = run_link_creation(backend, geometry, scene, mode)
        results[:] = [result]
        return times

    samples = repeat(once, measure, LINK_CREATION)
    moved = {LINK_CREATION: backend.bytes_moved(StageGroup.LINK_CREATION, scene,
                                                results[-1].counts)}
    method = backend.clock().method
    rows = [row for index, times in enumerate(samples)
            for row in rows_of(times, mode, "measure", index, method, moved)]
    return rows, results[-1]


def measure_point(backend: Backend, geometry: SceneGeometry, measure: Measure,
                  reference: ReferenceLookup | None) -> PointMeasurement:
    """Measures one point: the copy-bandwidth probe, upload, build and the first run, the
    correctness gate, then warm-up and repetitions of each mode, then the light half.
    ``peak_bytes`` is the peak device memory over all of it (from after the probe);
    ``lc_peak_bytes`` the peak during the last mode's link-creation runs alone (its window
    starts with that mode, so what earlier modes freed does not count; what stays allocated,
    the uploaded scene and a fast path's buffers, does).

    Raises:
        Exception: whatever a backend's link-creation stage raises (the sweep records the point
            as ``error``); a failure of the light half is returned in ``error`` instead.
    """
    rows = measure_light.copy_bandwidth_rows(backend)
    backend.reset_peak_memory()
    first, scene, result = _first_run(backend, geometry)
    rows += first
    comparison = None
    if reference is not None:
        comparison = compare_link_creation(host_copies(backend, result), reference(geometry),
                                           geometry.bins.cosine_weight)
    point_peak = backend.peak_memory_bytes()
    per_mode: dict[str, LinkCreation] = {}
    lc_peak = None
    for mode in measure.modes:
        backend.reset_peak_memory()
        mode_rows, per_mode[mode] = _measure_mode(backend, geometry, scene, measure, mode)
        rows += mode_rows
        lc_peak = backend.peak_memory_bytes()
        point_peak = _larger(point_peak, lc_peak)
    error = None
    if measure.bounces > 0 and backend.capabilities.transport:
        try:
            rows += measure_light.measure_light(backend, geometry, per_mode, measure, comparison)
        except Exception as failure:  # kept as the point's error; link creation rows stay
            error = f"light: {type(failure).__name__}: {failure}"
    return PointMeasurement(rows=rows, result=_with_staged_counts(per_mode, measure.modes[-1]),
                            comparison=comparison,
                            peak_bytes=_larger(point_peak, backend.peak_memory_bytes()),
                            error=error, lc_peak_bytes=lc_peak)


def _with_staged_counts(per_mode: dict[str, LinkCreation], last: str) -> LinkCreation:
    """The last mode's result, with what only a staged run sees (IV's link count before the
    reduction, the queue length of every round) taken from the staged mode where measured:
    a fused link creation reports neither."""
    staged = per_mode.get("staged")
    result = per_mode[last]
    if staged is None or staged is result:
        return result
    counts = replace(result.counts,
                     num_links_before_reduction=staged.counts.num_links_before_reduction,
                     queue_lengths=staged.counts.queue_lengths)
    return replace(result, counts=counts)


def _larger(a: int | None, b: int | None) -> int | None:
    return b if a is None else a if b is None else max(a, b)
