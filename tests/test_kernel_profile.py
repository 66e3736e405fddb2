"""``reports/gpu/kernel_profile.py`` on the CPU: every phase is timed and, where the backend's
profiler sees the device (OpenCL events on PoCL), its kernels are listed."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _script():
    spec = importlib.util.spec_from_file_location("kernel_profile",
                                                  ROOT / "reports/gpu/kernel_profile.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.slow
def test_the_profile_of_the_dynamic_frame_lists_each_phase_and_its_kernels(monkeypatch):
    pytest.importorskip("pyopencl")
    from framework.core.registry import available_backends
    from tests.devices import usable, why_none

    if "opencl" not in available_backends():
        pytest.skip("OpenCL backend unavailable")
    opencl = available_backends()["opencl"]
    if not usable(opencl, "cpu"):
        pytest.skip(why_none(opencl, "cpu"))
    script = _script()
    monkeypatch.setattr(script, "REPS", 2)
    result = script.profile("opencl", "cpu", "dynamic")
    assert set(result["phases"]) == {"lc", "direct", "bounce", "render"}
    for phase, row in result["phases"].items():
        assert row["wall_ms"] > 0, phase
        assert row["kernels"] > 0 and row["kernel_ms"] > 0, phase
        assert sum(item["calls"] for item in row["top"]) <= row["kernels"]
    assert any(item["name"] == "gather_ar" for item in result["phases"]["bounce"]["top"])
    assert result["NP"] > 0 and result["NL"] > 0
