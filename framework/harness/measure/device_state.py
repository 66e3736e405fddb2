"""The state of the machine around each point: GPU clocks, power and throttling, CPU load.

GPU state comes from NVML (``nvidia-ml-py``, the optional extra ``nvml``), imported only here
and only when a GPU device is sampled; without it, or without an NVIDIA driver, the GPU part
is absent and says why. On the CPU: the frequency governor and the load average, where the
operating system exposes them. ``sample`` is taken before and after every point; a point is
``throttled`` when a throttle reason other than idle or application clocks is active in
either sample.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from framework.core.stages import DeviceInfo

GOVERNOR = Path("/sys/devices/system/cpu/cpu0/cpufreq/scaling_governor")
# NVML's clocks-event (throttle) reason bits: these do not slow a busy device.
BENIGN_REASONS = {"gpu_idle", "applications_clocks_setting"}
REASON_BITS = {
    0x1: "gpu_idle", 0x2: "applications_clocks_setting", 0x4: "sw_power_cap",
    0x8: "hw_slowdown", 0x10: "sync_boost", 0x20: "sw_thermal_slowdown",
    0x40: "hw_thermal_slowdown", 0x80: "hw_power_brake_slowdown", 0x100: "display_clock_setting",
}


def cpu_state() -> dict[str, Any]:
    """The CPU frequency governor and the 1, 5 and 15 minute load averages (None where the
    system does not expose them)."""
    try:
        governor: str | None = GOVERNOR.read_text().strip()
    except OSError:
        governor = None
    try:
        load: list[float] | None = [round(v, 2) for v in os.getloadavg()]
    except OSError:
        load = None
    return {"governor": governor, "loadavg": load}


def decode_reasons(mask: int) -> list[str]:
    """NVML throttle-reason bit mask -> reason names (unknown bits as ``bit_0x...``)."""
    names = [name for bit, name in REASON_BITS.items() if mask & bit]
    unknown = mask & ~sum(REASON_BITS)
    return names + ([f"bit_{unknown:#x}"] if unknown else [])


def gpu_index(device: DeviceInfo) -> int | None:
    """The NVML index of a device: N of ``cuda:N``; 0 for another GPU device name (an OpenCL
    GPU), which is right on a one-GPU machine; None for a CPU device."""
    if device.kind != "gpu":
        return None
    prefix, _, number = device.name.partition(":")
    return int(number) if prefix == "cuda" and number.isdigit() else 0


def _nvml():
    """The NVML module, initialised, or the reason it is not there (a string)."""
    try:
        import pynvml
    except ImportError:
        return "nvidia-ml-py is not installed (pip install 'linkbench[nvml]')"
    try:
        pynvml.nvmlInit()
    except Exception as error:  # NVMLError_LibraryNotFound, _DriverNotLoaded ...: no NVML here
        return f"NVML unavailable: {type(error).__name__}: {error}"
    return pynvml


def _text(value: Any) -> str:
    return value.decode() if isinstance(value, bytes) else str(value)


def _reasons(nvml, handle) -> int:
    query = getattr(nvml, "nvmlDeviceGetCurrentClocksEventReasons", None) \
        or nvml.nvmlDeviceGetCurrentClocksThrottleReasons
    return int(query(handle))


def _read_gpu(nvml, index: int) -> dict[str, Any]:
    handle = nvml.nvmlDeviceGetHandleByIndex(index)
    mask = _reasons(nvml, handle)
    return {
        "index": index, "name": _text(nvml.nvmlDeviceGetName(handle)),
        "driver": _text(nvml.nvmlSystemGetDriverVersion()),
        "sm_clock_mhz": int(nvml.nvmlDeviceGetClockInfo(handle, nvml.NVML_CLOCK_SM)),
        "memory_clock_mhz": int(nvml.nvmlDeviceGetClockInfo(handle, nvml.NVML_CLOCK_MEM)),
        "sm_clock_max_mhz": int(nvml.nvmlDeviceGetMaxClockInfo(handle, nvml.NVML_CLOCK_SM)),
        "power_limit_w": nvml.nvmlDeviceGetEnforcedPowerLimit(handle) / 1e3,
        "power_draw_w": nvml.nvmlDeviceGetPowerUsage(handle) / 1e3,
        "temperature_c": int(nvml.nvmlDeviceGetTemperature(handle, nvml.NVML_TEMPERATURE_GPU)),
        "throttle_reasons": decode_reasons(mask),
    }


def gpu_state(index: int) -> dict[str, Any]:
    """NVML's view of GPU ``index``: name, driver, SM and memory clocks (MHz), the SM clock's
    maximum, enforced power limit and draw (W), temperature (C) and active throttle reasons;
    or ``{"unavailable": reason}``."""
    nvml = _nvml()
    if isinstance(nvml, str):
        return {"unavailable": nvml}
    try:
        return _read_gpu(nvml, index)
    except Exception as error:  # a query this card or driver lacks: recorded, not fatal
        return {"unavailable": f"{type(error).__name__}: {error}"}
    finally:
        nvml.nvmlShutdown()


def sample(device: DeviceInfo) -> dict[str, Any]:
    """The state around a point on ``device``: ``cpu`` always, ``gpu`` for GPU devices."""
    state: dict[str, Any] = {"cpu": cpu_state()}
    index = gpu_index(device)
    if index is not None:
        state["gpu"] = gpu_state(index)
    return state


def throttle_reasons(*states: dict[str, Any] | None) -> list[str]:
    """The throttle reasons (those that slow a busy GPU) active in any of ``states``."""
    found: list[str] = []
    for state in states:
        gpu = (state or {}).get("gpu") or {}
        found += [r for r in gpu.get("throttle_reasons", []) if r not in BENIGN_REASONS
                  and r not in found]
    return found


def throttled(before: dict[str, Any] | None, after: dict[str, Any] | None) -> bool | None:
    """Whether the GPU was throttled around a point; None where no GPU state was read."""
    read = [s for s in (before, after) if s and "throttle_reasons" in (s.get("gpu") or {})]
    if not read:
        return None
    return bool(throttle_reasons(*read))


def describe(state: dict[str, Any] | None) -> str:
    """One line: card, driver, clocks, power and temperature (or the CPU's governor and load)."""
    state = state or {}
    gpu = state.get("gpu") or {}
    cpu = state.get("cpu") or {}
    parts = []
    if "name" in gpu:
        parts.append(f"{gpu['name']}, driver {gpu['driver']}, SM {gpu['sm_clock_mhz']}/"
                     f"{gpu['sm_clock_max_mhz']} MHz, memory {gpu['memory_clock_mhz']} MHz, "
                     f"{gpu['power_draw_w']:.0f}/{gpu['power_limit_w']:.0f} W, "
                     f"{gpu['temperature_c']} C, throttle: "
                     f"{','.join(gpu['throttle_reasons']) or 'none'}")
    elif "unavailable" in gpu:
        parts.append(f"GPU state: {gpu['unavailable']}")
    if cpu:
        parts.append(f"CPU governor {cpu.get('governor') or '-'}, load "
                     f"{'/'.join(str(v) for v in cpu.get('loadavg') or []) or '-'}")
    return "; ".join(parts) or "-"
