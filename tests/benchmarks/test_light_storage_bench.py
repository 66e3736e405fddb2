"""pytest-benchmark: the light in both storages (docs/spec-choices.md, "Sparse light storage")
on every installed backend x device that keeps the sparse one, the canonical box at 64 bins,
A_min 1/256, fast mode, 3 bounces (``scenarios/storage.yaml``'s measure at a smaller size).

Skipped by the default ``pytest`` run (``--benchmark-skip`` in pyproject). Run it with

    pytest tests/benchmarks/test_light_storage_bench.py --benchmark-only

Each round is one ``framework.harness.measure.light.run_transport`` (the backend's clock,
synchronised): init_light and 3 bounces, the first of which resolves the sparse storage's
layout of the link set. ``extra_info["stage_ms"]`` holds every stage's time per round.
"""

from __future__ import annotations

import pytest

from framework.core.config import LinkConfig
from framework.core.geometry import SceneGeometry
from framework.core.registry import create_backend
from framework.harness.measure.light import iteration_stage, run_transport
from framework.harness.measure.point import run_link_creation
from tests.conftest import cornell_box

ROUNDS = 7
BOUNCES = 3


@pytest.mark.parametrize("storage", ["dense", "sparse"])
@pytest.mark.parametrize("method", ["ar", "iv"])
def test_light_in_either_storage(benchmark, backend_device, method, storage):
    backend = create_backend(*backend_device)
    if storage not in backend.capabilities.storages:
        pytest.skip(f"backend {backend_device[0]} keeps no {storage} light storage")
    config = LinkConfig(64, 1 / 256, method, storage=storage)
    geometry = SceneGeometry.build(cornell_box(), config)
    scene = backend.upload(geometry)
    backend.prepare(scene)
    _, creation = run_link_creation(backend, geometry, scene, "fast")
    runs: list[dict[str, float]] = []
    benchmark.pedantic(lambda: runs.append(run_transport(backend, creation, BOUNCES, "fast")[0]),
                       rounds=ROUNDS, warmup_rounds=1, iterations=1)
    samples = runs[-ROUNDS:]
    assert all(iteration_stage(BOUNCES) in t for t in samples)
    stages = dict.fromkeys(stage for times in samples for stage in times)
    benchmark.extra_info.update({
        "backend": backend_device[0], "device": backend_device[1], "method": method,
        "storage": storage, "timing": backend.clock().method, "NL": creation.counts.num_links,
        "stage_ms": {s: [t[s] for t in samples if s in t] for s in stages}})
