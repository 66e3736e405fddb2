"""The gate's false mismatches on random scenes: float32 backends against the reference.

Skipped by the default ``pytest`` run (it uses the ``benchmark`` fixture, and pyproject sets
``--benchmark-skip``). Run it with

    pytest tests/benchmarks/test_near_tie_sweep.py --benchmark-only -s

``LINKBENCH_NEAR_TIE_SEEDS`` sets the number of seeds (default 300). Seed k draws a random scene
of 10-40 faces (``framework.core.randomscene``), bins from 16, 64 and 256, A_min from 1/16 to
1/128 (1/64 at most at 256 bins, so a point stays under a second or so on a CPU), AR or IV and
the staged or fast mode. Every point's links, tree and recoded links are gated with the
geometry (``compare_link_creation``); the reference is float64, so every mismatch on these
scenes is a false one unless a backend is wrong. ``extra_info`` keeps the counts: points, points
with accepted near-ties, mismatches and the first few mismatches' messages.
"""

from __future__ import annotations

import os
import warnings

import numpy as np
import pytest

from framework.core.config import LinkConfig
from framework.core.errors import ScaleWarning
from framework.core.geometry import SceneGeometry
from framework.core.randomscene import random_scene
from framework.harness.gate.conformance import compare_link_creation
from framework.harness.measure.runs import host_link_creation
from tests.conftest import backend_device_params

FLOAT32_ON_CPU = {("warp", "cpu"), ("opencl", "opencl:pocl"), ("torch", "cpu")}
SEEDS = int(os.environ.get("LINKBENCH_NEAR_TIE_SEEDS", "300"))
SHOWN = 5


def sweep_point(seed: int) -> tuple[int, LinkConfig, str]:
    """(faces, configuration, mode) of seed ``seed``."""
    rng = np.random.default_rng(1_000_003 + seed)
    bins = int(rng.choice([16, 64, 256]))
    amins = [1 / 16, 1 / 32, 1 / 64] + ([1 / 128] if bins < 256 else [])
    return (int(rng.integers(10, 41)),
            LinkConfig(bins, float(rng.choice(amins)), str(rng.choice(["ar", "iv"]))),
            str(rng.choice(["staged", "fast"])))


def gate_seed(name: str, device: str, seed: int) -> tuple[bool, int, str]:
    """(ok, links accepted as near-ties, the gate's message) of one seed."""
    faces, config, mode = sweep_point(seed)
    scene = random_scene(seed, faces)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ScaleWarning)
        geometry = SceneGeometry.build(scene, config)
        _, want = host_link_creation("reference", "cpu", scene, config)
        _, got = host_link_creation(name, device, scene, config, mode)
    result = compare_link_creation(got, want, geometry=geometry)
    return result.ok, result.near_tie_links, f"seed {seed} {config.label()} {mode}: {result}"


def _float32_cpu_params() -> list:
    return [p for p in backend_device_params(False)
            if tuple(p.values[0]) in FLOAT32_ON_CPU or p.values[0][1] is None]


@pytest.mark.parametrize("float32_device", _float32_cpu_params())
def test_no_false_mismatch_on_random_scenes(benchmark, float32_device):
    name, device = float32_device
    outcomes: list[tuple[bool, int, str]] = []
    benchmark.pedantic(lambda: outcomes.extend(gate_seed(name, device, s) for s in range(SEEDS)),
                       rounds=1, iterations=1)
    failed = [message for ok, _, message in outcomes if not ok]
    tied = sum(1 for _, links, _ in outcomes if links)
    benchmark.extra_info.update({"backend": name, "device": device, "points": len(outcomes),
                                 "points_with_near_ties": tied, "mismatches": len(failed),
                                 "first_mismatches": failed[:SHOWN]})
    print(f"\n{name}:{device}: {len(outcomes)} points, {tied} with accepted near-ties, "
          f"{len(failed)} mismatches")
    assert failed == [], "\n".join(failed[:SHOWN])
