"""The light half of a point's measurement, and the device's copy-bandwidth probe.

After link creation, each mode's result is lit: direct light, initial light and K bounces
(``framework.flow.transport``), first once (phase ``first``: JIT and first allocations), then warm-up
and repetitions like link creation. Rows: one per light stage (summed over the K bounces) and
``IT1`` .. ``ITK``, the cumulative time after 1 .. K bounces (Table 1's IT columns). The light
gate compares each mode's last light with the reference backend's after the same bounces, on
every point: the reference's light is quick beside its link creation, which every gate needs
anyway (256 bins, A_min 1/1024, AR, 992k links on 2 CPU cores: 11 s for link creation, 1.4 s
for direct light and one bounce, 1.7 s for three).
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from framework.core.config import LinkConfig
from framework.core.geometry import SceneGeometry
from framework.core.outputs import LightField
from framework.core.scene import Scene
from framework.core.stages import Backend, StageGroup
from framework.core.timing import Clock, HostClock, StageTimer
from framework.flow.pipeline import LinkCreation
from framework.flow.transport import LightTransport, transport
from framework.harness.gate.conformance import Comparison, compare_light
from framework.harness.gate.reference_cache import REFERENCE
from framework.harness.measure.repetition import CacheControl, Row, repeat, rows_of
from framework.harness.sweep.scenario import Measure
from framework.harness.models.traffic import bounce_bytes_of

PROBE_BYTES = 256 * 2 ** 20  # above most CPUs' last-level cache share
PROBE_RUNS = 3
COPY_STAGE = "copy"
PROBE = "probe"
_PROBES: dict[tuple[str, str], list[Row]] = {}


def iteration_stage(bounces: int) -> str:
    """Row stage of the cumulative time after ``bounces`` bounces: ``IT1``, ``IT2``, ..."""
    return f"IT{bounces}"


def run_transport(backend: Backend, creation: LinkCreation, bounces: int, mode: str
                  ) -> tuple[dict[str, float], LightTransport]:
    """One timed light transport on a link-creation result: the harness's unit for the light.

    Returns:
        (stage -> ms, with ``IT1`` .. ``ITK``; the backend-native LightTransport).
    """
    timer = StageTimer(backend.clock())
    light = transport(backend, creation.scene, creation.tree, creation.recoded, bounces, timer,
                      mode)
    return {**timer.times(), **light.iteration_ms()}, light


def _bounce_bytes(backend: Backend, geometry: SceneGeometry, creation: LinkCreation,
                  bounces: int) -> dict[str, int | None]:
    """Bytes of 1..K bounces: the backend's own count, else the framework's model for its
    light layout (``Backend.light_bin_bytes``), else none."""
    per_bounce = backend.bytes_moved(StageGroup.BOUNCE, creation.scene, creation.counts)
    if per_bounce is None and backend.light_bin_bytes is not None:
        per_bounce = bounce_bytes_of(geometry, creation.counts,
                                     backend.tree_to_host(creation.tree), backend.light_bin_bytes)
    if per_bounce is None:
        return {}
    moved: dict[str, int | None] = {iteration_stage(k): k * per_bounce
                                    for k in range(1, bounces + 1)}
    moved[str(StageGroup.BOUNCE)] = bounces * per_bounce
    return moved


def reference_light(scene: Scene, config: LinkConfig, bounces: int) -> LightField:
    """The reference backend's light after ``bounces`` bounces (``harness.gate.reference_cache``:
    computed once per scene x configuration x bounces), in the dense storage whatever
    ``config.storage`` is: the light of either storage is gated against the paper's bins."""
    return REFERENCE.light(scene, config.dense(), bounces)


def light_gate(geometry: SceneGeometry, creation: LinkCreation, got: LightField | None,
               bounces: int, comparison: Comparison) -> None:
    """Adds the light comparison of ``got`` (host light after ``bounces``) to ``comparison``.

    Where the link gate accepted near-tie decisions, the reference's light is computed on the
    backend's links (``comparison.retraced``), so the tie's light is expected, not excused.
    ``got`` is None only where no light was measured (a backend without light transport).
    """
    if got is None:
        comparison.notes.append("light: none measured, so none checked")
        return
    if comparison.retraced is not None:
        want = comparison.retraced.light(bounces)
    else:
        want = reference_light(geometry.scene, geometry.config, bounces)
    compare_light(got, want, comparison)


def _measure_mode(backend: Backend, geometry: SceneGeometry, creation: LinkCreation,
                  measure: Measure, mode: str, cache: CacheControl
                  ) -> tuple[list[Row], LightTransport]:
    """Warm-up and repetitions of one mode's light; returns the rows and the last light."""
    for _ in range(measure.warmup):
        run_transport(backend, creation, measure.bounces, mode)
    lights: list[LightTransport] = []

    def once() -> dict[str, float]:
        lights.clear()  # the previous light is freed first: a backend may reuse its arrays
        times, light = run_transport(backend, creation, measure.bounces, mode)
        lights[:] = [light]
        return times

    samples = repeat(once, measure, iteration_stage(measure.bounces), cache.before)
    moved = _bounce_bytes(backend, geometry, creation, measure.bounces)
    method = backend.clock().method
    rows = [row for index, times in enumerate(samples)
            for row in rows_of(times, mode, "measure", index, method, moved, cache.state)]
    return rows, lights[-1]


def measure_light(backend: Backend, geometry: SceneGeometry, creations: dict[str, LinkCreation],
                  measure: Measure, read_back: bool, cache: CacheControl = CacheControl()
                  ) -> tuple[list[Row], dict[str, LightField]]:
    """The light rows of one point: a first run, then each mode's repetitions.

    Args:
        creations: mode -> that mode's link-creation result (backend-native), lit in that mode.
        read_back: whether to return each mode's last light on the host, for the light gate
            (the caller compares it after the point, so that the reference's work never falls
            between repetitions).
        cache: how repetitions treat the device's cache (``repetition.cache_control``).
    Returns:
        (rows, mode -> host light after ``measure.bounces``).
    Raises:
        Exception: whatever a light stage of the backend raises.
    """
    first_mode = next(iter(creations))
    times, _ = run_transport(backend, creations[first_mode], measure.bounces, first_mode)
    rows = rows_of(times, first_mode, "first", 0, backend.clock().method)
    lights: dict[str, LightField] = {}
    for mode, creation in creations.items():
        mode_rows, light = _measure_mode(backend, geometry, creation, measure, mode, cache)
        rows += mode_rows
        if read_back:
            lights[mode] = backend.light_to_host(light.light, light.direct)
    return rows, lights


def _device_kind(backend: Backend) -> str | None:
    return next((d.kind for d in type(backend).devices() if d.name == backend.device), None)


def _host_copy(nbytes: int) -> Callable[[], None]:
    source = np.ones(nbytes // 8)
    target = np.empty_like(source)
    return lambda: np.copyto(target, source)


def _probe(backend: Backend) -> list[Row]:
    copy = backend.copy_probe(PROBE_BYTES)
    clock: Clock = backend.clock()
    if copy is None:
        if _device_kind(backend) != "cpu":
            return []
        copy, clock = _host_copy(PROBE_BYTES), HostClock()
    copy()  # first touch and page faults, untimed
    rows = []
    for index in range(PROBE_RUNS):
        start = clock.mark()
        copy()
        end = clock.mark()
        rows.append({"mode": PROBE, "phase": PROBE, "repetition": index, "stage": COPY_STAGE,
                     "ms": clock.elapsed_ms(start, end), "timing": clock.method,
                     "bytes": 2 * PROBE_BYTES, "cache": "warm"})
    return rows


def copy_bandwidth_rows(backend: Backend) -> list[Row]:
    """Rows timing one ``PROBE_BYTES`` device-to-device copy (read + write), measured once per
    backend and device in a process and repeated in every point file; empty where the device's
    bandwidth cannot be measured (a non-CPU device whose backend has no ``copy_probe``)."""
    key = (backend.name, backend.device)
    if key not in _PROBES:
        _PROBES[key] = _probe(backend)
    return [dict(row) for row in _PROBES[key]]
