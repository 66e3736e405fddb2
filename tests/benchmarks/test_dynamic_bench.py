"""pytest-benchmark: frames per second of the fully dynamic box at Figure 1's scale, on every
installed backend x device.

Skipped by the default ``pytest`` run (``--benchmark-skip`` in pyproject). Run it with

    pytest tests/benchmarks/test_dynamic_bench.py --benchmark-only --benchmark-json dynamic.json

Each round is one frame of ``scenarios/dynamic.yaml`` at the next time of the loop, built from
scratch (``framework.dynamic.frames.render_frame``: pose, link creation, direct light, 3 Antiradiance
bounces, render at 512 x 512), posed on the host or, where the backend declares it, on the
device (``Capabilities.device_posing``, as ``linkbench animate --posing device``).
pytest-benchmark times the whole frame; ``extra_info`` holds the frame rate (median and worst
frame), the median ms per phase on the backend's clock, the posing, and the range of NP and NL
over the frames.
"""

from __future__ import annotations

import numpy as np
import pytest

from framework.core.geometry import SceneGeometry
from framework.core.registry import create_backend
from framework.dynamic.frames import (PHASES, FrameResult, device_posing, frame_camera,
                                      prepare_ms, render_frame)
from framework.flow.pipeline import MODES
from framework.harness.sweep.animation_file import load_animated_scenario
from tests.conftest import ROOT

DYNAMIC = ROOT / "scenarios" / "dynamic.yaml"
FRAMES = 6


def _extra_info(backend_device, backend, mode: str, frames: list[FrameResult],
                build_ms: float) -> dict:
    totals = np.array([f.phases["frame"] for f in frames])
    return {"scenario": "dynamic", "backend": backend_device[0], "device": backend_device[1],
            "mode": mode, "timing": backend.clock().method, "frames": len(frames),
            "fps_median": float(1e3 / np.median(totals)), "fps_worst": float(1e3 / totals.max()),
            "phase_median_ms": {p: float(np.median([f.phases[p] for f in frames]))
                                for p in PHASES},
            "NP": [min(f.counts.num_patches for f in frames),
                   max(f.counts.num_patches for f in frames)],
            "NL": [min(f.counts.num_links for f in frames),
                   max(f.counts.num_links for f in frames)],
            "build_ms": build_ms}


@pytest.mark.parametrize("posing", ["host", "device"])
@pytest.mark.parametrize("mode", MODES)
def test_dynamic_frames(benchmark, backend_device, mode, posing):
    scenario = load_animated_scenario(DYNAMIC)
    backend = create_backend(*backend_device)
    if not backend.capabilities.transport:
        pytest.skip(f"backend {backend_device[0]} declares no light transport")
    if posing == "device" and not device_posing(backend, "auto"):
        pytest.skip(f"backend {backend_device[0]} declares no device posing")
    rest = SceneGeometry.build(scenario.scene, scenario.config) if posing == "device" else None
    build_ms = prepare_ms(backend, scenario)
    camera = frame_camera(scenario)
    times = iter(np.tile(scenario.animation.times(FRAMES), 2))
    frames: list[FrameResult] = []
    benchmark.pedantic(lambda: frames.append(render_frame(backend, scenario, float(next(times)),
                                                          camera, mode, rest=rest)),
                       rounds=FRAMES, warmup_rounds=1, iterations=1)
    frames = frames[-FRAMES:]
    assert all(f.pixels.shape == (scenario.render.height, scenario.render.width, 3)
               for f in frames)
    assert all(f.counts.num_links > 0 for f in frames)
    benchmark.extra_info.update(_extra_info(backend_device, backend, mode, frames, build_ms),
                                posing=posing)
