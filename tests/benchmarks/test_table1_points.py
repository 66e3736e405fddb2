"""pytest-benchmark suite: a few Table 1 rows on every installed backend x device.

Skipped by the default ``pytest`` run (``--benchmark-skip`` in pyproject). Run it with

    pytest tests/benchmarks --benchmark-only --benchmark-json benchmarks.json
    linkbench report benchmarks.json --table 1

Each benchmark times the harness's own unit of work (``framework.harness.measure.point.run_link_creation``,
``framework.harness.measure.light.run_transport``: the backend's clock, synchronised), and stores the
harness-clock time of every stage per round in ``extra_info["stage_ms"]`` together with the
point and its counts, which is what ``linkbench report`` reads.
"""

from __future__ import annotations

import pytest

from framework.core.config import LinkConfig, format_amin, parse_amin
from framework.core.geometry import BinTables, SceneGeometry
from framework.core.registry import create_backend, get_backend
from framework.flow.pipeline import MODES, LinkCreation
from framework.harness.gate.conformance import compare_link_creation
from framework.harness.measure.point import host_copies, run_link_creation
from framework.harness.measure.light import iteration_stage, run_transport
from framework.harness.measure.runs import link_creation
from framework.harness.sweep.scenario import Point
from tests.conftest import cornell_box

ROUNDS = 5
POINTS = [pytest.param(LinkConfig(bins, parse_amin(amin, "suite", "a_min"), method, 0),
                       id=f"{method}-n{bins}-a{amin.replace('/', '_')}")
          for bins, amin in ((64, "1/16"), (64, "1/64"), (256, "1/16")) for method in ("ar", "iv")]


def _prepared(backend_device: tuple[str, str], config: LinkConfig):
    name, device = backend_device
    backend = create_backend(name, device)
    geometry = SceneGeometry.build(cornell_box(), config)
    scene = backend.upload(geometry)
    backend.prepare(scene)
    backend.synchronize()
    return backend, geometry, scene


def _status(backend_device: tuple[str, str], config: LinkConfig, backend, result) -> str:
    if backend_device[0] == "reference":
        return "ok"
    reference = link_creation(create_backend("reference", "cpu"), cornell_box(), config)[1]
    cosine = BinTables.build(config).cosine_weight
    ok = compare_link_creation(host_copies(backend, result), reference, cosine).ok
    return "ok" if ok else "mismatch"


def _extra_info(backend_device, config: LinkConfig, mode: str, backend, result: LinkCreation,
                samples: list[dict[str, float]], status: str) -> dict:
    name, device = backend_device
    kind = next(d.kind for d in get_backend(name).devices() if d.name == device)
    c = result.counts
    stages = dict.fromkeys(stage for times in samples for stage in times)
    return {"point": Point(config, name, device).key, "bins": config.bins, "a_min": config.a_min,
            "a_min_label": format_amin(config.a_min), "method": config.method,
            "push_down": config.push_down, "backend": name, "device": device,
            "device_kind": kind, "mode": mode, "timing": backend.clock().method,
            "stage_ms": {s: [t[s] for t in samples if s in t] for s in stages},
            "NP": c.num_patches, "NL": c.num_links,
            "NL_before_reduction": c.num_links_before_reduction, "MB": c.megabytes,
            "rounds": c.rounds, "peak_bytes": backend.peak_memory_bytes(), "status": status}


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("config", POINTS)
def test_link_creation(benchmark, backend_device, config, mode):
    backend, geometry, scene = _prepared(backend_device, config)
    runs: list[dict[str, float]] = []
    last: list[LinkCreation] = []  # only the last result is kept (device memory)

    def once() -> None:
        times, result = run_link_creation(backend, geometry, scene, mode)
        runs.append(times)
        last[:] = [result]

    benchmark.pedantic(once, rounds=ROUNDS, warmup_rounds=1, iterations=1)
    samples, result = runs[-ROUNDS:], last[0]
    assert result.counts.num_links > 0 and all("link_creation" in t for t in samples)
    benchmark.extra_info.update(_extra_info(backend_device, config, mode, backend, result,
                                            samples, _status(backend_device, config, backend,
                                                             result)))


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("config", POINTS)
def test_one_bounce(benchmark, backend_device, config, mode):
    backend, geometry, scene = _prepared(backend_device, config)
    if not backend.capabilities.transport:
        pytest.skip(f"backend {backend_device[0]} declares no light transport")
    _, creation = run_link_creation(backend, geometry, scene, mode)
    runs: list[dict[str, float]] = []
    benchmark.pedantic(lambda: runs.append(run_transport(backend, creation, 1, mode)[0]),
                       rounds=ROUNDS, warmup_rounds=1, iterations=1)
    samples = runs[-ROUNDS:]
    assert all(iteration_stage(1) in t for t in samples)
    status = "ok" if backend_device[0] == "reference" else "unchecked"
    benchmark.extra_info.update(_extra_info(backend_device, config, mode, backend, creation,
                                            samples, status))
