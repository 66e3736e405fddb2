"""pytest-benchmark: link creation of scenes of thousands of faces, Warp on the CPU, fast mode.

Skipped by the default ``pytest`` run (``--benchmark-skip`` in pyproject). Run it with

    pytest tests/benchmarks/test_thousands_of_faces.py --benchmark-only \
        --benchmark-json thousands.json

Each scene is ``random_scene`` of F random quads (sides 0.2-0.6 m) in a 6 m cube, at 64 bins,
A_min 1/256, Implicit Visibility. The root round's F (F - 1) ordered pairs are streamed in
chunks of ``LINKBENCH_ROOT_CHUNK`` pairs (``framework.flow.roots``), so memory follows the
links that survive. The memory guard must accept each scene under the default limit. The first
call (the staged observation and the plan's recording) is made and timed apart; pytest-benchmark
times the replays. ``extra_info`` holds the counts, the guard's estimate, and the process's peak
resident memory over the first call and the replays (Linux ``VmHWM``, reset after the upload
through ``/proc/self/clear_refs``; else the process's peak since it started, and
``peak_rss_since`` says which) beside its resident memory before them (``rss_before_mb``: the
imports, the scene and earlier parameters' leftovers).
"""

from __future__ import annotations

import resource
import time
from pathlib import Path

import pytest

from framework.core.config import LinkConfig
from framework.core.geometry import SceneGeometry
from framework.core.randomscene import random_scene
from framework.core.registry import available_backends, create_backend
from framework.flow.pipeline import create_links, untimed
from framework.flow.roots import num_root_pairs, root_chunks
from framework.harness.models.memory import check_memory

FACES = [300, 1000, 3000]
CONFIG = LinkConfig(64, 1 / 256, "iv")
DEFAULT_LIMIT_GB = 8.0
STATUS = Path("/proc/self/status")
CLEAR_REFS = Path("/proc/self/clear_refs")


def _reset_peak_rss() -> str:
    """Resets the process's peak resident memory where Linux allows it; what the peak then
    counts from (``benchmark`` or ``process start``)."""
    try:
        CLEAR_REFS.write_text("5")
        return "benchmark"
    except OSError:
        return "process start"


def _rss_mb(field: str) -> float | None:
    """The process's ``VmHWM`` (peak) or ``VmRSS`` (now) resident memory in MB, None where
    ``/proc`` has none."""
    if STATUS.exists():
        for line in STATUS.read_text().splitlines():
            if line.startswith(f"{field}:"):
                return int(line.split()[1]) / 1024
    return None


def _peak_rss_mb() -> float:
    """The process's peak resident memory in MB (VmHWM, else ru_maxrss)."""
    peak = _rss_mb("VmHWM")
    return peak if peak is not None else resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


@pytest.mark.parametrize("faces", FACES)
def test_thousands_of_faces_warp_cpu_fast(benchmark, faces):
    if "warp" not in available_backends():
        pytest.skip("warp is not installed")
    scene = random_scene(1, faces, with_light=False, sides=(0.2, 0.6), extent=6.0)
    estimate = check_memory(scene, CONFIG, DEFAULT_LIMIT_GB, "thousands of faces")
    backend = create_backend("warp", "cpu")
    geometry = SceneGeometry.build(scene, CONFIG)
    uploaded = backend.upload(geometry)
    since, before = _reset_peak_rss(), _rss_mb("VmRSS")
    start = time.perf_counter()
    first = create_links(backend, geometry, untimed(backend), "fast", uploaded)
    backend.synchronize()
    plan_s = time.perf_counter() - start
    runs = []

    def run():
        runs.append(create_links(backend, geometry, untimed(backend), "fast", uploaded))
        backend.synchronize()

    benchmark.pedantic(run, rounds=3 if faces < 3000 else 2, warmup_rounds=0, iterations=1)
    counts = runs[-1].counts
    assert counts.num_links == first.counts.num_links > 0
    benchmark.extra_info.update({
        "faces": faces, "root_pairs": num_root_pairs(faces),
        "root_chunks": len(root_chunks(faces)), "config": CONFIG.label(),
        "NL": counts.num_links, "NL_before_reduction": counts.num_links_before_reduction,
        "NP": counts.num_patches, "rounds": counts.rounds, "first_call_s": plan_s,
        "rss_before_mb": before, "peak_rss_mb": _peak_rss_mb(), "peak_rss_since": since,
        "estimate_gib": estimate / 2 ** 30})
