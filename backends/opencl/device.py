"""OpenCL devices: discovery and names, and the device stages of ``Backend`` (build, work-group
probe, clocks, synchronisation, peak memory, copy probe, kernel times), each taking the runtime
(``device_runtime.Runtime``) first.

Names are ``opencl:<platform>`` or ``opencl:<platform>:<index>``. The platform part is the
platform's name in lower case, first word (``NVIDIA CUDA`` -> ``nvidia``), with the well-known
long names shortened (``Portable Computing Language`` -> ``pocl``). A platform with several
devices gives each an index suffix (``opencl:nvidia:0``, ``opencl:nvidia:1``); the bare platform
name then means index 0.

Contexts are made once per device and shared by every backend instance on it
(``device_runtime.shared_context``), so the program cache (per context and options) is hit
across instances.
"""

from __future__ import annotations

import contextlib
import functools
import re
from collections.abc import Callable, Iterator

import numpy as np
import pyopencl as cl

from backends.opencl import device_check, device_probe
from backends.opencl.device_runtime import MarkerClock, NamedDevice, Runtime
from framework.toolkit import BackendUnavailableError, DeviceInfo

PREFIX = "opencl"
PLATFORM_ALIASES = {"portable computing language": "pocl"}


# ----- discovery and names -----------------------------------------------------------------------
def platform_short_name(platform_name: str) -> str:
    """``nvidia`` for ``NVIDIA CUDA``, ``pocl`` for ``Portable Computing Language``, ``intel``
    for ``Intel(R) OpenCL``: lower case, first word, letters, digits, ``_`` and ``-`` only."""
    lowered = platform_name.strip().lower()
    if lowered in PLATFORM_ALIASES:
        return PLATFORM_ALIASES[lowered]
    lowered = re.sub(r"\((r|tm|c)\)", "", lowered)
    words = lowered.split()
    first = re.sub(r"[^a-z0-9_-]", "", words[0]) if words else ""
    return first or "platform"


def _platforms() -> list[cl.Platform]:
    try:
        return cl.get_platforms()
    except cl.Error:  # no ICD loader entries: no platform at all
        return []


def _platform_devices(platform: cl.Platform) -> list[cl.Device]:
    try:
        return platform.get_devices()
    except cl.Error:  # a platform without devices raises DEVICE_NOT_FOUND
        return []


def device_names(platforms: list[tuple[str, int]]) -> list[list[str]]:
    """Names of the devices of each platform, given (platform name, device count) pairs;
    platforms with the same short name share one index sequence, and a short name with
    several devices numbers them all."""
    totals: dict[str, int] = {}
    for platform, count in platforms:
        short = platform_short_name(platform)
        totals[short] = totals.get(short, 0) + count
    seen: dict[str, int] = {}
    names = []
    for platform, count in platforms:
        short = platform_short_name(platform)
        first = seen.get(short, 0)
        seen[short] = first + count
        if totals[short] == 1:
            names.append([f"{PREFIX}:{short}"])
        else:
            names.append([f"{PREFIX}:{short}:{first + i}" for i in range(count)])
    return names


def platform_identity(platform_name: str, version: str, vendor: str,
                      devices: list[str]) -> tuple:
    """What makes a platform distinct: the same driver registered twice with the ICD loader
    (two vendor files naming one library) shows up as two platforms with equal identities.
    Several cards of one vendor are several devices of one platform, not several platforms."""
    return (platform_name, version, vendor, tuple(devices))


def _distinct(platforms: list[cl.Platform]) -> list[tuple[cl.Platform, list[cl.Device]]]:
    seen, kept = set(), []
    for platform in platforms:
        devices = _platform_devices(platform)
        identity = platform_identity(platform.name, platform.version, platform.vendor,
                                     [f"{d.name}/{d.global_mem_size}" for d in devices])
        if identity not in seen:
            seen.add(identity)
            kept.append((platform, devices))
    return kept


@functools.cache
def named_devices() -> tuple[NamedDevice, ...]:
    """Every OpenCL device present, named (``device_names``), each platform once even where the
    ICD loader lists its driver twice. Cached for the process."""
    distinct = _distinct(_platforms())
    platforms = [platform for platform, _ in distinct]
    devices = [found for _, found in distinct]
    names = device_names([(p.name, len(d)) for p, d in zip(platforms, devices)])
    return tuple(NamedDevice(name, device) for platform_names, platform_devices
                 in zip(names, devices) for name, device in zip(platform_names, platform_devices))


def find_device(name: str) -> NamedDevice:
    """The device called ``name``; ``opencl`` alone is the first device present and
    ``opencl:<platform>`` the first of that platform.

    Raises:
        BackendUnavailableError: no such device; the message lists the devices present.
    """
    present = named_devices()
    for entry in present:
        if name == entry.name or (name == PREFIX and entry is present[0]):
            return entry
    for entry in present:
        if entry.name == f"{name}:0":
            return entry
    raise BackendUnavailableError(
        f"no OpenCL device {name!r}; present: {[entry.name for entry in present]}")


# ----- the device stages of Backend --------------------------------------------------------------
def devices() -> list[DeviceInfo]:
    """Every OpenCL device present (``named_devices``), as the framework lists devices."""
    return [entry.info() for entry in named_devices()]


def probe(name: str) -> None:
    """Builds and runs one tiny kernel on device ``name`` (``device_check.probe``).

    Raises:
        BackendUnavailableError: no such device.
        DeviceUnusableError: it cannot build or run the kernel (the cause in one line).
    """
    device_check.probe(find_device(name))


def absent_devices() -> list[str]:
    """Why no OpenCL GPU is listed, where none is: the platforms that were found."""
    present = named_devices()
    if any(entry.kind == "gpu" for entry in present):
        return []
    platforms = sorted({entry.name.split(":")[1] for entry in present})
    return [f"no OpenCL GPU: platforms found: {', '.join(platforms) or 'none'}"]


def build(runtime: Runtime) -> dict[str, float]:
    """Builds every program now (nothing is built again for this device and options in this
    process). Returns the host seconds each program took to build, 0 for programs that were
    already built; the harness reports them apart from run time. Some drivers (PoCL) still
    finish a kernel for its work-group size at its first launch, so a warm-up run is needed as
    well before timing."""
    return runtime.programs.build()


def prepare(runtime: Runtime, scene) -> None:
    """Builds every program ahead of the timed run (see ``build``) and chooses the work-group
    size of element-wise kernels for this device by a short probe on ``scene``
    (``device_probe.choose_local_size``; measured once per device and build options)."""
    build(runtime)
    device_probe.choose_local_size(runtime, scene)


def copy_probe(runtime: Runtime, nbytes: int) -> Callable[[], None]:
    """A device-to-device copy of ``nbytes`` between two buffers allocated here."""
    source = runtime.full(nbytes, np.uint8, 0)
    target = runtime.empty(nbytes, np.uint8)
    return lambda: runtime.copy(target, source, nbytes)


def cache_flusher(runtime: Runtime, nbytes: int) -> Callable[[], None]:
    """A fill of ``nbytes`` of device memory (``Backend.cache_flusher``), in a buffer outside
    the pool, so the peak-memory window does not count it."""
    buffer = cl.Buffer(runtime.context, cl.mem_flags.READ_WRITE, nbytes)
    pattern = np.zeros(1, dtype=np.uint8)
    return lambda: cl.enqueue_fill_buffer(runtime.queue, buffer, pattern, 0, nbytes)


def synchronize(runtime: Runtime) -> None:
    """Waits until the runtime's queue is empty."""
    runtime.finish()


def clock(runtime: Runtime) -> MarkerClock:
    """Markers on the runtime's profiling queue (``MarkerClock``)."""
    return MarkerClock(runtime.queue)


def peak_memory_bytes(runtime: Runtime) -> int | None:
    """Peak bytes in use since the last reset: the memory pool's active buffers and the pools of
    the live recordings (``Runtime.live_bytes``)."""
    return runtime.peak_bytes


def memory_in_use_bytes(runtime: Runtime) -> int:
    """Bytes in use now, as ``peak_memory_bytes`` counts them (``Runtime.live_bytes``)."""
    return runtime.live_bytes()


def reset_peak_memory(runtime: Runtime) -> None:
    """Starts the peak from the bytes in use now."""
    runtime.peak_bytes = runtime.live_bytes()


@contextlib.contextmanager
def kernel_times(runtime: Runtime) -> Iterator[list[tuple[str, float]]]:
    """``Backend.kernel_times``: the profiling events of the kernels the block launches live
    (``Runtime.launched``; a recording's replays are not seen), (kernel name, device ms) each,
    read once each event is complete. A block inside another also gives its launches to the
    outer one."""
    times: list[tuple[str, float]] = []
    outer, launched = runtime.launched, []
    runtime.launched = launched
    try:
        yield times
    finally:
        runtime.launched = outer
        if outer is not None:
            outer.extend(launched)
    for name, event in launched:
        event.wait()
        times.append((name, (event.profile.end - event.profile.start) * 1e-6))
