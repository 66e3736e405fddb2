"""GPU state through NVML (a fake module on the CPU), CPU state, and the throttled flag."""

from __future__ import annotations

import sys
import types

import pytest

from framework.core.stages import DeviceInfo
from framework.harness.measure import device_state

GPU = DeviceInfo("cuda:1", "gpu", "a card")


def _fake_nvml(reasons: int, calls: list) -> types.ModuleType:
    nvml = types.ModuleType("pynvml")
    nvml.NVML_CLOCK_SM, nvml.NVML_CLOCK_MEM, nvml.NVML_TEMPERATURE_GPU = 0, 2, 0
    nvml.nvmlInit = lambda: calls.append("init")
    nvml.nvmlShutdown = lambda: calls.append("shutdown")
    nvml.nvmlDeviceGetHandleByIndex = lambda index: calls.append(index) or f"handle{index}"
    nvml.nvmlDeviceGetName = lambda handle: b"NVIDIA H100 80GB HBM3"
    nvml.nvmlSystemGetDriverVersion = lambda: "550.54.15"
    nvml.nvmlDeviceGetClockInfo = lambda handle, kind: {0: 1755, 2: 2619}[kind]
    nvml.nvmlDeviceGetMaxClockInfo = lambda handle, kind: 1980
    nvml.nvmlDeviceGetEnforcedPowerLimit = lambda handle: 700_000
    nvml.nvmlDeviceGetPowerUsage = lambda handle: 350_500
    nvml.nvmlDeviceGetTemperature = lambda handle, kind: 61
    nvml.nvmlDeviceGetCurrentClocksEventReasons = lambda handle: reasons
    return nvml


def test_gpu_state_is_read_through_nvml(monkeypatch):
    calls = []
    monkeypatch.setitem(sys.modules, "pynvml", _fake_nvml(0x4 | 0x1, calls))
    state = device_state.sample(GPU)
    gpu = state["gpu"]
    assert calls == ["init", 1, "shutdown"]  # the index of cuda:1; NVML closed again
    assert gpu["name"] == "NVIDIA H100 80GB HBM3" and gpu["driver"] == "550.54.15"
    assert (gpu["sm_clock_mhz"], gpu["memory_clock_mhz"], gpu["sm_clock_max_mhz"]) == \
        (1755, 2619, 1980)
    assert gpu["power_limit_w"] == 700.0 and gpu["power_draw_w"] == 350.5
    assert gpu["throttle_reasons"] == ["gpu_idle", "sw_power_cap"]
    assert device_state.throttled(state, state) is True
    line = device_state.describe(state)
    assert "H100" in line and "SM 1755/1980 MHz" in line and "sw_power_cap" in line


def test_idle_or_application_clocks_are_not_throttling(monkeypatch):
    monkeypatch.setitem(sys.modules, "pynvml", _fake_nvml(0x1 | 0x2, []))
    state = device_state.sample(GPU)
    assert device_state.throttled(state, state) is False


def test_without_nvml_the_gpu_state_says_why_and_nothing_is_flagged(monkeypatch):
    monkeypatch.setitem(sys.modules, "pynvml", None)  # import fails
    state = device_state.sample(GPU)
    assert "nvidia-ml-py is not installed" in state["gpu"]["unavailable"]
    assert device_state.throttled(state, state) is None
    cpu = device_state.sample(DeviceInfo("cpu", "cpu"))
    assert "gpu" not in cpu and set(cpu["cpu"]) == {"governor", "loadavg"}


def test_unknown_throttle_bits_are_kept():
    assert device_state.decode_reasons(0x8 | 0x10000) == ["hw_slowdown", "bit_0x10000"]


def test_a_throttled_point_is_flagged_in_the_report(tmp_path):
    import json
    import textwrap

    from typer.testing import CliRunner

    from framework.cli.app import app
    from tests.conftest import CORNELL_BOX
    scenario = tmp_path / "s.yaml"
    scenario.write_text(textwrap.dedent(f"""\
        scene: {CORNELL_BOX}
        axes: {{bins: [16], a_min: [1/4], method: [ar], backend: [reference]}}
        measure: {{warmup: 0, repeats: 1}}
        """))
    runner = CliRunner()
    out = tmp_path / "run"
    assert runner.invoke(app, ["run", str(scenario), "--out", str(out)]).exit_code == 0
    path = next((out / "points").glob("*.json"))
    document = json.loads(path.read_text())
    document["summary"]["throttled"] = True
    path.write_text(json.dumps(document))
    result = runner.invoke(app, ["report", str(out)])
    assert result.exit_code == 0, result.output
    assert "Throttled: reference:cpu ar-n16-a1_4-p0" in result.output
    assert "Device state: reference:cpu: CPU governor" in result.output


def test_real_nvml_reads_a_present_gpu():
    pynvml = pytest.importorskip("pynvml", reason="nvidia-ml-py is not installed")
    try:
        pynvml.nvmlInit()
    except Exception as error:  # no driver: the documented skip
        pytest.skip(f"no NVIDIA GPU or driver: {type(error).__name__}")
    pynvml.nvmlShutdown()
    gpu = device_state.gpu_state(0)
    assert gpu["sm_clock_mhz"] > 0 and gpu["power_limit_w"] > 0
