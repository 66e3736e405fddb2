"""One OpenCL device: discovery and names, the runtime (context, profiling queue, memory pool,
programs, launches), the marker clock, and the device stages of ``Backend`` (build, clocks,
synchronisation, peak memory, copy probe), each taking the runtime first.

Names are ``opencl:<platform>`` or ``opencl:<platform>:<index>``. The platform part is the
platform's name in lower case, first word (``NVIDIA CUDA`` -> ``nvidia``), with the well-known
long names shortened (``Portable Computing Language`` -> ``pocl``). A platform with several
devices gives each an index suffix (``opencl:nvidia:0``, ``opencl:nvidia:1``); the bare platform
name then means index 0.

Contexts are made once per device and shared by every backend instance on it, so the program
cache (per context and options) is hit across instances.
"""

from __future__ import annotations

import functools
import re
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pyopencl as cl
import pyopencl.tools as cl_tools

from backends.opencl.kernels.programs import DeviceFeatures, Programs, build_options
from framework.core.errors import BackendUnavailableError
from framework.core.stages import DeviceInfo

PREFIX = "opencl"
PLATFORM_ALIASES = {"portable computing language": "pocl"}
#: Work-group size of element-wise kernels, by device kind.
LOCAL_SIZE = {"cpu": 64, "gpu": 256}


# ----- discovery and names -----------------------------------------------------------------------
@dataclass(frozen=True)
class NamedDevice:
    """One OpenCL device and the name users pass for it."""

    name: str
    device: cl.Device

    @property
    def kind(self) -> str:
        """``cpu`` for CPU devices, ``gpu`` for every other type (GPUs, accelerators)."""
        return "cpu" if self.device.type & cl.device_type.CPU else "gpu"

    def info(self) -> DeviceInfo:
        device = self.device
        description = (f"{device.name.strip()} ({device.platform.name.strip()}, "
                       f"{device.max_compute_units} compute units)")
        return DeviceInfo(self.name, self.kind, description)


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


# ----- the runtime -------------------------------------------------------------------------------
@functools.cache
def shared_context(device: cl.Device) -> cl.Context:
    """The process's context on ``device``."""
    return cl.Context([device])


@dataclass(frozen=True)
class DeviceArray:
    """A buffer of ``length`` elements of ``dtype`` on the device (pooled or plain)."""

    buffer: cl.MemoryObjectHolder
    dtype: np.dtype
    length: int


class MarkerClock:
    """Times stages with ``enqueue_marker`` events of a profiling queue: a marker completes when
    everything enqueued before it has, so the difference of two markers' end times is the device
    time of the work between them."""

    method = "opencl_marker"

    def __init__(self, queue: cl.CommandQueue):
        self._queue = queue

    def mark(self) -> cl.Event:
        return cl.enqueue_marker(self._queue)

    def elapsed_ms(self, start: cl.Event, end: cl.Event) -> float:
        end.wait()
        return (end.profile.end - start.profile.end) * 1e-6


#: The pattern sizes clEnqueueFillBuffer accepts (bytes).
FILL_PATTERN_SIZES = frozenset(1 << shift for shift in range(8))


class Runtime:
    """Queue, pool and programs on one named device.

    Args:
        named: the device.
        use_int64_atomics: use the one-pass 64-bit atom_min where the device offers it; False
            forces the two-pass form (None: decide from the device).
        use_float_atomic_add: use the native float atomic add where the device offers it; False
            forces the compare-and-swap loop (None: decide from the device).
        form_factor_double: evaluate ill-conditioned recode form factors again in double
            (cl_khr_fp64); False keeps them float32 (None: where the device offers it).

    Raises:
        ValueError: a feature was requested that the device lacks.
    """

    def __init__(self, named: NamedDevice, use_int64_atomics: bool | None = None,
                 use_float_atomic_add: bool | None = None,
                 form_factor_double: bool | None = None):
        self.named = named
        self.device = named.device
        self.features = DeviceFeatures.of(self.device)
        self.int64_atomics = _choose("int64 atomics", use_int64_atomics,
                                     self.features.int64_atomics, named.name)
        self.float_atomic_add = _choose("float atomic add", use_float_atomic_add,
                                        self.features.float_atomic_add, named.name)
        self.form_factor_double = _choose("double form factor (cl_khr_fp64)", form_factor_double,
                                          self.features.fp64, named.name)
        self.context = shared_context(self.device)
        self.queue = cl.CommandQueue(
            self.context, self.device, properties=cl.command_queue_properties.PROFILING_ENABLE)
        self.pool = cl_tools.MemoryPool(cl_tools.ImmediateAllocator(self.queue))
        self.programs = Programs(self.context, build_options(
            self.features, self.int64_atomics, self.float_atomic_add, self.form_factor_double))
        self.local_size = min(LOCAL_SIZE[named.kind], self.device.max_work_group_size)
        self.peak_bytes = 0
        if self.float_atomic_add:
            self.float_atomic_add = self._native_float_add(forced=bool(use_float_atomic_add))

    def _native_float_add(self, forced: bool) -> bool:
        """Whether the built light program has the native float add (the compiler defines
        __opencl_c_ext_fp32_global_atomic_add); raises ValueError if it was forced on and is
        missing."""
        flag = self.full(1, np.int32, 0)
        self.launch_group("light", "float_atomic_add_is_native", 1, flag)
        native = bool(self.read_item(flag, 0))
        if forced and not native:
            raise ValueError(f"float atomic add requested but the compiler for {self.named.name} "
                             "has no global fp32 atomic add")
        return native

    # ----- memory -----------------------------------------------------------------------------
    def empty(self, length: int, dtype) -> DeviceArray:
        """An uninitialised pooled array of ``length`` (>= 0) elements."""
        dtype = np.dtype(dtype)
        buffer = self.pool.allocate(max(length, 1) * dtype.itemsize)
        self.peak_bytes = max(self.peak_bytes, self.pool.active_bytes)
        return DeviceArray(buffer, dtype, length)

    def full(self, length: int, dtype, value) -> DeviceArray:
        """A pooled array of ``length`` elements of ``dtype`` filled with ``value`` (a scalar,
        or one element's components for a vector dtype such as ``(float32, 4)``).

        The fill pattern is exactly one element (``np.array([value], dtype)`` would expand a
        vector dtype to 4 elements, a 64-byte pattern that OpenCL refuses unless the buffer's
        size is a multiple of it); an element whose size is not a valid OpenCL pattern size
        (1, 2, 4, ..., 128 bytes) is filled by a copy from the host.
        """
        array = self.empty(length, dtype)
        if length:
            pattern = np.empty(1, dtype=array.dtype)
            pattern[0] = value
            nbytes = length * array.dtype.itemsize
            if pattern.nbytes in FILL_PATTERN_SIZES:
                cl.enqueue_fill_buffer(self.queue, array.buffer, pattern, 0, nbytes)
            else:
                cl.enqueue_copy(self.queue, array.buffer, np.repeat(pattern, length, axis=0))
        return array

    def upload(self, host: np.ndarray) -> DeviceArray:
        """A pooled copy of a contiguous host array (flattened)."""
        host = np.ascontiguousarray(host)
        array = self.empty(host.size, host.dtype)
        if host.size:
            cl.enqueue_copy(self.queue, array.buffer, host)
        return array

    def to_host(self, array: DeviceArray, length: int | None = None) -> np.ndarray:
        """The first ``length`` (default all) elements on the host (blocking)."""
        length = array.length if length is None else length
        host = np.empty(length, dtype=array.dtype)
        if length:
            cl.enqueue_copy(self.queue, host, array.buffer)
        return host

    def read_item(self, array: DeviceArray, index: int):
        """One element, read to the host (blocking)."""
        host = np.empty(1, dtype=array.dtype)
        cl.enqueue_copy(self.queue, host, array.buffer, src_offset=index * array.dtype.itemsize)
        return host[0]

    def copy(self, dst: DeviceArray, src: DeviceArray, length: int) -> None:
        """Copies the first ``length`` elements of ``src`` into ``dst`` on the device."""
        if length:
            cl.enqueue_copy(self.queue, dst.buffer, src.buffer,
                            byte_count=length * src.dtype.itemsize)

    # ----- launches ---------------------------------------------------------------------------
    def launch(self, program: str, kernel: str, count: int, *args) -> None:
        """Runs ``kernel`` with one work-item per element of ``count`` (rounded up to the
        work-group size; kernels test ``gid < count``). Python ints become int32, floats
        float32, DeviceArrays their buffers. Nothing is launched for count 0."""
        if count <= 0:
            return
        groups = -(-count // self.local_size)
        knl = self.programs.kernel(program, kernel)
        knl.set_args(*(_kernel_arg(a) for a in args))
        cl.enqueue_nd_range_kernel(self.queue, knl, (groups * self.local_size,),
                                   (self.local_size,))

    def launch_group(self, program: str, kernel: str, local_size: int, *args) -> None:
        """Runs ``kernel`` as a single work-group of ``local_size`` work-items."""
        knl = self.programs.kernel(program, kernel)
        knl.set_args(*(_kernel_arg(a) for a in args))
        cl.enqueue_nd_range_kernel(self.queue, knl, (local_size,), (local_size,))

    def finish(self) -> None:
        self.queue.finish()


def _kernel_arg(value):
    if isinstance(value, DeviceArray):
        return value.buffer
    if isinstance(value, (bool, np.bool_)):
        return np.int32(int(value))
    if isinstance(value, int):
        return np.int32(value)
    if isinstance(value, float):
        return np.float32(value)
    return value


def _choose(what: str, wanted: bool | None, offered: bool, device: str) -> bool:
    if wanted is None:
        return offered
    if wanted and not offered:
        raise ValueError(f"{what} requested but device {device} does not offer it")
    return bool(wanted)


# ----- the device stages of Backend --------------------------------------------------------------
def devices() -> list[DeviceInfo]:
    """Every OpenCL device present (``named_devices``), as the framework lists devices."""
    return [entry.info() for entry in named_devices()]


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
    """Builds every program ahead of the timed run (see ``build``)."""
    build(runtime)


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
    """Peak bytes in use in the backend's memory pool since the last reset."""
    return runtime.peak_bytes


def reset_peak_memory(runtime: Runtime) -> None:
    """Starts the peak from the bytes the pool holds now."""
    runtime.peak_bytes = runtime.pool.active_bytes
