"""The runtime of one OpenCL device: the shared context, the in-order profiling queue, the memory
pool, the programs and the launches, the recordings (``recording``) and the marker clock.

Every stage function of the backend takes a ``Runtime`` first. Element-wise kernels are launched
with the runtime's work-group size, chosen per device by a probe at prepare time
(``kernels.worksize``) and cached per device name for the process.
"""

from __future__ import annotations

import contextlib
import functools
import weakref
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import numpy as np
import pyopencl as cl
import pyopencl.tools as cl_tools

from backends.opencl.kernels.programs import DeviceFeatures, Programs, build_options
from backends.opencl.device_recording import Recording
from framework.toolkit import DeviceInfo

#: Work-group size of element-wise kernels by device kind, until a probe has measured one.
LOCAL_SIZE = {"cpu": 64, "gpu": 256}
#: Work-items per compact patch of the per-patch light kernels (direct light, local) by device
#: kind: a GPU's lanes split a patch's loop and store its bins side by side; a CPU's work-item
#: runs the loop alone (its lanes would only add barriers).
PATCH_LANES = {"cpu": 1, "gpu": 32}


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
    """Queue, pool and programs on one named device (``NamedDevice``).

    Args:
        named: the device.
        use_int64_atomics: use the one-pass 64-bit atom_min where the device offers it; False
            forces the two-pass form (None: decide from the device).
        use_float_atomic_add: use the native float atomic add where the device offers it; False
            forces the compare-and-swap loop (None: decide from the device).
        form_factor_double: evaluate ill-conditioned recode form factors again in double
            (cl_khr_fp64); False keeps them float32 (None: where the device offers it).
        bin_search_double: bin search (and recode's distances) in double from float64 face
            records (cl_khr_fp64); False keeps float32 with the boundary tolerance (None:
            where the device offers it).

    Raises:
        ValueError: a feature was requested that the device lacks.
    """

    def __init__(self, named: NamedDevice, use_int64_atomics: bool | None = None,
                 use_float_atomic_add: bool | None = None,
                 form_factor_double: bool | None = None,
                 bin_search_double: bool | None = None):
        self.named = named
        self.device = named.device
        self.features = DeviceFeatures.of(self.device)
        self.int64_atomics = _choose("int64 atomics", use_int64_atomics,
                                     self.features.int64_atomics, named.name)
        self.float_atomic_add = _choose("float atomic add", use_float_atomic_add,
                                        self.features.float_atomic_add, named.name)
        self.form_factor_double = _choose("double form factor (cl_khr_fp64)", form_factor_double,
                                          self.features.fp64, named.name)
        self.bin_search_double = _choose("double bin search (cl_khr_fp64)", bin_search_double,
                                         self.features.fp64, named.name)
        self.context = shared_context(self.device)
        self.queue = cl.CommandQueue(
            self.context, self.device, properties=cl.command_queue_properties.PROFILING_ENABLE)
        self.pool = cl_tools.MemoryPool(cl_tools.ImmediateAllocator(self.queue))
        self.programs = Programs(self.context, build_options(
            self.features, self.int64_atomics, self.float_atomic_add, self.form_factor_double,
            self.bin_search_double))
        self.local_size = min(LOCAL_SIZE[named.kind], self.device.max_work_group_size)
        lanes = min(PATCH_LANES[named.kind], self.device.max_work_group_size)
        self.patch_lanes = 1 << (lanes.bit_length() - 1)  # lanes_sum halves: a power of two
        self.peak_bytes = 0
        self._recording: Recording | None = None
        #: Where set to a list, each live launch appends (kernel name, its event) to it (the
        #: kernel profiler's times).
        self.launched: list[tuple[str, cl.Event]] | None = None
        self._recordings: weakref.WeakSet[Recording] = weakref.WeakSet()
        if self.float_atomic_add:
            self.float_atomic_add = self._native_float_add(forced=bool(use_float_atomic_add))

    def _native_float_add(self, forced: bool) -> bool:
        """Whether the built light program has the native float add (the compiler defines
        __opencl_c_ext_fp32_global_atomic_add, or the NVIDIA form was built); raises ValueError
        if it was forced on and is missing."""
        flag = self.full(1, np.int32, 0)
        self.launch_group("light", "float_atomic_add_is_native", 1, flag)
        native = bool(self.read_item(flag, 0))
        if forced and not native:
            raise ValueError(f"float atomic add requested but the compiler for {self.named.name} "
                             "has no global fp32 atomic add")
        return native

    # ----- recordings -------------------------------------------------------------------------
    @contextlib.contextmanager
    def recording(self) -> Iterator[Recording]:
        """Inside the block, launches, fills and copies are recorded instead of enqueued, and
        allocations come from the recording's pool (``device_recording.Recording``); reading the
        device raises RuntimeError there. ``Recording.replay`` enqueues them afterwards."""
        if self._recording is not None:
            raise RuntimeError("the runtime is already recording")
        self._recording = Recording(self.queue)
        self._recordings.add(self._recording)
        try:
            yield self._recording
        finally:
            self._recording = None

    def live_bytes(self) -> int:
        """Device bytes in use: the pool's active buffers and every live recording's pool."""
        return self.pool.active_bytes + sum(r.nbytes for r in self._recordings)

    def _not_recording(self, what: str) -> None:
        if self._recording is not None:
            raise RuntimeError(f"{what} while recording: a replay cannot read the device")

    # ----- memory -----------------------------------------------------------------------------
    def empty(self, length: int, dtype) -> DeviceArray:
        """An uninitialised pooled array of ``length`` (>= 0) elements (from the recording's
        pool while recording)."""
        dtype = np.dtype(dtype)
        pool = self.pool if self._recording is None else self._recording.pool
        buffer = pool.allocate(max(length, 1) * dtype.itemsize)
        self.peak_bytes = max(self.peak_bytes, self.live_bytes())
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
                self._fill(array.buffer, pattern, nbytes)
            else:
                self._copy(array.buffer, np.repeat(pattern, length, axis=0))
        return array

    def fill(self, array: DeviceArray, value) -> None:
        """Sets every element of ``array`` to ``value`` on the device (a vector dtype such as
        ``(float32, 4)``: every component)."""
        pattern = np.full(1, value, dtype=array.dtype)
        self._fill(array.buffer, pattern, max(array.length, 1) * array.dtype.itemsize)

    def upload(self, host: np.ndarray) -> DeviceArray:
        """A pooled copy of a contiguous host array (flattened)."""
        host = np.ascontiguousarray(host)
        array = self.empty(host.size, host.dtype)
        if host.size:
            self._copy(array.buffer, host)
        return array

    def to_host(self, array: DeviceArray, length: int | None = None) -> np.ndarray:
        """The first ``length`` (default all) elements on the host (blocking)."""
        host = np.empty(array.length if length is None else length, dtype=array.dtype)
        self.to_host_into(array, host)
        return host

    def to_host_into(self, array: DeviceArray, out: np.ndarray) -> None:
        """The first ``out.size`` elements copied into the contiguous host array ``out``
        (blocking)."""
        self._not_recording("to_host_into")
        if out.size:
            cl.enqueue_copy(self.queue, out, array.buffer)

    def read_later(self, array: DeviceArray, length: int) -> Callable[[], np.ndarray]:
        """The first ``length`` elements' copy to the host, enqueued now and not waited for:
        the returned function waits for it (once the queue has run the commands before it)
        and returns the (length,) host array."""
        self._not_recording("read_later")
        host = np.empty(length, dtype=array.dtype)
        event = cl.enqueue_copy(self.queue, host, array.buffer, is_blocking=False) if length \
            else None

        def wait() -> np.ndarray:
            if event is not None:
                event.wait()
            return host
        return wait

    def read_item(self, array: DeviceArray, index: int):
        """One element, read to the host (blocking)."""
        self._not_recording("read_item")
        host = np.empty(1, dtype=array.dtype)
        cl.enqueue_copy(self.queue, host, array.buffer, src_offset=index * array.dtype.itemsize)
        return host[0]

    def copy(self, dst: DeviceArray, src: DeviceArray, length: int) -> None:
        """Copies the first ``length`` elements of ``src`` into ``dst`` on the device."""
        if length:
            self._copy(dst.buffer, src.buffer, byte_count=length * src.dtype.itemsize)

    def _fill(self, buffer, pattern: np.ndarray, nbytes: int) -> None:
        if self._recording is not None:
            self._recording.fill(buffer, pattern, nbytes)
        else:
            cl.enqueue_fill_buffer(self.queue, buffer, pattern, 0, nbytes)

    def _copy(self, dst, src, **kwargs) -> None:
        if self._recording is not None:
            self._recording.copy(dst, src, **kwargs)
        else:
            cl.enqueue_copy(self.queue, dst, src, **kwargs)

    # ----- launches ---------------------------------------------------------------------------
    def launch(self, program: str, kernel: str, count: int, *args) -> None:
        """Runs ``kernel`` with one work-item per element of ``count`` (rounded up to the
        work-group size; kernels test ``gid < count``). Scalars are packed as the kernel's
        parameters declare them, DeviceArrays pass their buffers. Nothing is launched for
        count 0."""
        if count > 0:
            self.launch_groups(program, kernel, -(-count // self.local_size), self.local_size,
                               *args)

    def launch_per_patch(self, program: str, kernel: str, patches: int, *args) -> None:
        """Runs ``kernel`` with ``patch_lanes`` consecutive work-items for each of ``patches``
        patches, in work-groups of a multiple of the lanes; the kernel's last two arguments are
        the lanes and a local float4 scratch of the work-group size (``lanes_sum``)."""
        lanes = self.patch_lanes
        local = max(lanes, self.local_size - self.local_size % lanes)
        groups = -(-patches * lanes // local)
        self.launch_groups(program, kernel, groups, local, *args, lanes,
                           cl.LocalMemory(16 * local))

    def group_size(self, program: str, kernels: tuple[str, ...], most: int) -> int:
        """The largest power of two work-items a group, at most ``most``, the device's limit
        and each of ``kernels``' (of ``program``) work-group limit."""
        limits = [most, self.device.max_work_group_size]
        for name in kernels:
            limits.append(self.programs.kernel(program, name).get_work_group_info(
                cl.kernel_work_group_info.WORK_GROUP_SIZE, self.device))
        return 1 << (max(1, min(limits)).bit_length() - 1)

    def launch_group(self, program: str, kernel: str, local_size: int, *args) -> None:
        """Runs ``kernel`` as a single work-group of ``local_size`` work-items."""
        self.launch_groups(program, kernel, 1, local_size, *args)

    def launch_groups(self, program: str, kernel: str, groups: int, local_size: int,
                      *args) -> None:
        """Runs ``kernel`` as ``groups`` work-groups of ``local_size`` work-items (kernels that
        share work within a group, such as the tiled scan). Nothing is launched for 0 groups.
        While recording, the launch gets a kernel object of its own (``Recording.launch``)."""
        if groups <= 0:
            return
        values = tuple(_kernel_arg(a) for a in args)
        if self._recording is not None:
            self._recording.launch(self.programs.new_kernel(program, kernel), values,
                                   groups * local_size, local_size)
            return
        event = self.programs.kernel(program, kernel)(self.queue, (groups * local_size,),
                                                      (local_size,), *values)
        if self.launched is not None:
            self.launched.append((kernel, event))

    def finish(self) -> None:
        self.queue.finish()


def _kernel_arg(value):
    """A launch argument as PyOpenCL takes it: a DeviceArray's buffer; scalars as they are
    (packed into the parameter's declared type, ``programs.declare_scalars``)."""
    if isinstance(value, DeviceArray):
        return value.buffer
    if isinstance(value, np.bool_):
        return int(value)
    return value


def _choose(what: str, wanted: bool | None, offered: bool, device: str) -> bool:
    if wanted is None:
        return offered
    if wanted and not offered:
        raise ValueError(f"{what} requested but device {device} does not offer it")
    return bool(wanted)
