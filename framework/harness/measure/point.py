"""The harness's measurement of one point on one backend and device.

It owns warm-up, repetitions and synchronisation; the backend's clock decides how a time is
taken (device events or host perf_counter after a sync), and every row records it. The first run
(JIT, kernel build, first allocations) is kept apart as phase ``first``. Repetitions go on until
``measure.repeats`` runs, ``measure.min_time_s`` of measured time and, where asked, the noise
target ``measure.noise`` (relative IQR of the total) are reached, or ``measure.max_repeats``;
with ``measure.cache: cold`` the device's cache is flushed before each, outside the timed region.
After link creation, ``measure.bounces > 0`` adds the light half (``framework.harness.measure.light``).
Every result (the first run, each mode's last repetition and its light) is gated against the
reference after the point's measurements.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from typing import Any, Callable

from framework.core.geometry import SceneGeometry
from framework.core.outputs import CompactTree, LightField, RecodedLinks
from framework.core.stages import Backend, Stage, StageGroup
from framework.core.timing import StageTimer
from framework.flow.pipeline import LinkCreation, create_links
from framework.harness.measure import light as measure_light
from framework.harness.gate.conformance import Comparison, HostLinkCreation, compare_link_creation
from framework.harness.models.light_memory import light_megabytes
from framework.harness.measure.repetition import (
    HOST_TIMING,
    LINK_CREATION,
    CacheControl,
    Row,
    cache_control,
    repeat,
    rows_of,
)
from framework.harness.sweep.scenario import Measure

ReferenceLookup = Callable[[SceneGeometry], HostLinkCreation]


@dataclass
class PointMeasurement:
    """Timing rows (mode, phase, repetition, stage, ms, timing, bytes, cache) and the counts of
    one point.

    Attributes:
        gates: the correctness gate of each measured result against the reference: ``first``
            (the first, staged run) and every mode of ``measure.modes`` (that mode's last
            repetition: links, tree, recoded links, and its light where the light half runs);
            empty when unchecked.
        comparison: all of ``gates`` in one (ok only if every gate is; notes prefixed with
            the gate's name); None when unchecked.
        error: why the light half failed (its link-creation rows are kept).
        notes: observations that are not failures (a cold cache that could not be had).
        light_megabytes: the light state's MiB of the last mode's links, ``dense`` and
            ``sparse`` (``harness.models.light_memory``), whichever storage ran.
    """

    rows: list[Row]
    result: LinkCreation
    comparison: Comparison | None
    peak_bytes: int | None
    error: str | None = None
    lc_peak_bytes: int | None = None
    lc_own_bytes: int | None = None
    gates: dict[str, Comparison] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    light_megabytes: dict[str, float] = field(default_factory=dict)


def combined(gates: dict[str, Comparison]) -> Comparison | None:
    """Every gate in one Comparison: failed if any failed, notes as ``<gate>: <note>``."""
    if not gates:
        return None
    result = Comparison(ok=all(g.ok for g in gates.values()),
                        mismatched_links=max(g.mismatched_links for g in gates.values()))
    result.notes = [f"{name}: {note}" for name, gate in gates.items() for note in gate.notes]
    return result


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


@dataclass
class ModeMemory:
    """Device memory of one mode's link creation: ``in_use`` as the mode begins (the scene,
    earlier modes' results), the warm-up's peak (a fused path's first call observes and plans
    there), and ``peak``, the high water of the timed repetitions (plans built, the steady
    state). None where the backend cannot say."""

    backend: Backend
    in_use: int | None = None
    warmup_peak: int | None = None
    peak: int | None = None

    def begin(self) -> None:
        self.backend.reset_peak_memory()
        self.in_use = self.backend.memory_in_use_bytes()

    def warmed(self) -> None:
        self.warmup_peak = self.backend.peak_memory_bytes()
        self.backend.reset_peak_memory()

    def end(self) -> None:
        self.peak = self.backend.peak_memory_bytes()

    @property
    def highest(self) -> int | None:
        return _larger(self.warmup_peak, self.peak)

    @property
    def own(self) -> int | None:
        """What the repetitions add to what was in use as the mode began: the link
        creation's plans, temporaries and results."""
        if self.peak is None or self.in_use is None:
            return None
        return max(self.peak - self.in_use, 0)


def _measure_mode(backend: Backend, geometry: SceneGeometry, scene: Any, measure: Measure,
                  mode: str, cache: CacheControl, memory: ModeMemory | None = None
                  ) -> tuple[list[Row], LinkCreation]:
    """Warm-up then repetitions of one mode (each after ``cache.before``, where cold); rows
    carry the backend's bytes where known. ``memory`` (where given) begins before the
    warm-up, is ``warmed`` after it and ends after the repetitions."""
    memory = memory or ModeMemory(backend)
    memory.begin()
    for _ in range(measure.warmup):
        run_link_creation(backend, geometry, scene, mode)
    memory.warmed()
    results: list[LinkCreation] = []  # only the last, freed before the next is made

    def once() -> dict[str, float]:
        results.clear()  # a repetition holds one result, as a user's call would
        times, result = run_link_creation(backend, geometry, scene, mode)
        results[:] = [result]
        return times

    samples = repeat(once, measure, LINK_CREATION, cache.before)
    memory.end()
    moved = {LINK_CREATION: backend.bytes_moved(StageGroup.LINK_CREATION, scene,
                                                results[-1].counts)}
    method = backend.clock().method
    rows = [row for index, times in enumerate(samples)
            for row in rows_of(times, mode, "measure", index, method, moved, cache.state)]
    return rows, results[-1]


def _gates(geometry: SceneGeometry, results: dict[str, HostLinkCreation],
           lights: dict[str, LightField], creations: dict[str, LinkCreation], bounces: int,
           reference: ReferenceLookup) -> dict[str, Comparison]:
    """Each host result against the reference, and each mode's light where its links agree."""
    compared: dict[str, Comparison] = {}   # by result digest: a mode that made the same
    gates = {}                              # result as another is not compared again
    for name, host in results.items():
        digest = host.digest()
        if digest not in compared:
            compared[digest] = compare_link_creation(host, reference(geometry),
                                                     geometry.bins.cosine_weight, geometry)
        gates[name] = replace(compared[digest], notes=list(compared[digest].notes))
    if bounces > 0:
        for mode, creation in creations.items():
            if gates[mode].ok:
                measure_light.light_gate(geometry, creation, lights.get(mode), bounces,
                                         gates[mode])
    return gates


def _light(backend: Backend, geometry: SceneGeometry, per_mode: dict[str, LinkCreation],
           measure: Measure, read_back: bool, cache: CacheControl
           ) -> tuple[list[Row], dict[str, LightField], str | None]:
    """The light half, where asked and declared: (rows, host lights, error or None)."""
    if measure.bounces == 0 or not backend.capabilities.transport:
        return [], {}, None
    try:
        rows, lights = measure_light.measure_light(backend, geometry, per_mode, measure,
                                                   read_back, cache)
    except Exception as failure:  # kept as the point's error; link creation rows stay
        return [], {}, f"light: {type(failure).__name__}: {failure}"
    return rows, lights, None


def measure_point(backend: Backend, geometry: SceneGeometry, measure: Measure,
                  reference: ReferenceLookup | None) -> PointMeasurement:
    """Measures one point: the copy-bandwidth probe, upload, build and the first run, then
    warm-up and repetitions of each mode, then the light half. Where ``reference`` is given,
    every result is read back as it is made (the first run and each mode's last repetition,
    and that mode's light) and gated against the reference after the point's measurements
    (``PointMeasurement.gates``), so that the reference's work never falls between timed
    runs. ``peak_bytes`` is the peak device memory over all of it (from after the probe);
    ``lc_peak_bytes`` the peak during the last mode's timed link-creation runs (its window
    opens after that mode's warm-up, so what earlier modes freed does not count; what stays
    allocated, the uploaded scene, earlier modes' results and a fast path's buffers, does);
    ``lc_own_bytes`` that peak less what was in use as the mode began (``ModeMemory.own``).

    Raises:
        Exception: whatever a backend's link-creation stage raises (the sweep records the point
            as ``error``); a failure of the light half is returned in ``error`` instead.
    """
    check = reference is not None
    rows = measure_light.copy_bandwidth_rows(backend)
    cache = cache_control(backend, measure)  # its buffer is allocated before the window opens
    backend.reset_peak_memory()
    first, scene, result = _first_run(backend, geometry)
    rows += first
    hosts = {"first": host_copies(backend, result)} if check else {}
    point_peak = backend.peak_memory_bytes()
    per_mode: dict[str, LinkCreation] = {}
    memory = ModeMemory(backend)
    for mode in measure.modes:
        memory = ModeMemory(backend)
        mode_rows, per_mode[mode] = _measure_mode(backend, geometry, scene, measure, mode, cache,
                                                  memory)
        rows += mode_rows
        point_peak = _larger(point_peak, memory.highest)
        if check:  # read back now: a fused path's buffers are reused by its next call
            hosts[mode] = host_copies(backend, per_mode[mode])
    light_rows, lights, error = _light(backend, geometry, per_mode, measure, check, cache)
    peak = _larger(point_peak, backend.peak_memory_bytes())
    gates = _gates(geometry, hosts, lights, per_mode, measure.bounces if not error else 0,
                   reference) if check else {}
    last = measure.modes[-1]
    light_mb = light_megabytes(*_tree_and_recoded(backend, per_mode[last], hosts.get(last)),
                               geometry.config)
    return PointMeasurement(rows=rows + light_rows, light_megabytes=light_mb,
                            result=_with_staged_counts(per_mode, last),
                            comparison=combined(gates), peak_bytes=peak, error=error,
                            lc_peak_bytes=memory.peak, lc_own_bytes=memory.own, gates=gates,
                            notes=[cache.note] if cache.note else [])


def _tree_and_recoded(backend: Backend, result: LinkCreation,
                      host: HostLinkCreation | None) -> tuple[CompactTree, RecodedLinks]:
    """The host tree and recoded links of ``result`` (``host``'s where it was read back)."""
    if host is not None:
        return host.tree, host.recoded
    return backend.tree_to_host(result.tree), backend.recoded_to_host(result.recoded)


def _with_staged_counts(per_mode: dict[str, LinkCreation], last: str) -> LinkCreation:
    """The last mode's result, with what only a staged run sees (the queue length of every
    round) taken from the staged mode where measured, and IV's link count before the reduction
    with it (a fused link creation reports the same count)."""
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
