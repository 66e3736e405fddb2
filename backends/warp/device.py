"""Warp runtime set-up, device discovery, the CUDA event clock, peak memory, the copy probe and
the kernel module load (``prepare``)."""

from __future__ import annotations

import contextlib
import ctypes
import functools
import os
import sys
import time
from collections.abc import Callable, Iterator

import warp as wp

from framework.toolkit import DeviceInfo, DeviceUnusableError, first_line

# Before any module is built: no banner, no per-module load lines (warnings still shown).
wp.config.quiet = True
wp.config.log_level = wp.LOG_WARNING

KERNEL_MODULES = ("backends.warp.kernels.refine", "backends.warp.kernels.rounds",
                  "backends.warp.kernels.tree", "backends.warp.kernels.recode",
                  "backends.warp.kernels.reduce", "backends.warp.kernels.light",
                  "backends.warp.kernels.levels",
                  "backends.warp.kernels.per_patch", "backends.warp.kernels.render",
                  "backends.warp.kernels.pose")

# CUmemPool_attribute value of CU_MEMPOOL_ATTR_USED_MEM_HIGH in the CUDA driver API.
_USED_MEM_HIGH = 8


CUDA_DRIVERS = ("libcuda.so", "libcuda.so.1", "nvcuda.dll")


@functools.cache
def cuda_driver_present() -> bool:
    """Whether the NVIDIA CUDA driver library loads (Warp needs it for ``cuda:N`` devices)."""
    for name in CUDA_DRIVERS:
        try:
            ctypes.CDLL(name)
        except OSError:
            continue
        return True
    return False


@contextlib.contextmanager
def _stderr_discarded():
    """Points file descriptor 2 at the null device: Warp's native code prints there directly."""
    sys.stderr.flush()
    saved = os.dup(2)
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), 2)
        yield
    finally:
        os.dup2(saved, 2)
        os.close(saved)


@functools.cache
def init_warp() -> None:
    """Initialises Warp once, quietly (it prints a banner otherwise). Without a CUDA driver,
    Warp's native warning that GPU execution is unavailable is not printed: no GPU is expected
    there, and ``devices`` lists the host CPU alone."""
    wp.config.quiet = True
    if cuda_driver_present():
        wp.init()
        return
    with _stderr_discarded():
        wp.init()


def devices() -> list[DeviceInfo]:
    """The host CPU and every CUDA device Warp finds, float32."""
    init_warp()
    found = [DeviceInfo("cpu", "cpu", f"Warp {wp.__version__} on the host CPU, float32")]
    for device in wp.get_cuda_devices():
        found.append(DeviceInfo(device.alias, "gpu",
                                f"Warp {wp.__version__} on {device.name} "
                                f"(sm_{device.arch}), float32"))
    return found


def absent_devices() -> list[str]:
    """Why no CUDA device is listed, where none is."""
    init_warp()
    if wp.get_cuda_devices():
        return []
    if not wp.is_cuda_available():
        return ["no CUDA device: no NVIDIA driver found"]
    return ["no CUDA device visible"]


def probe(name: str) -> None:
    """Fills four integers on device ``name``, copies them into a second array and reads them
    back: the device's allocator, memset and copies, without compiling a kernel (a module
    build costs seconds; ``warmup`` compiles them, timed as ``build``).

    Raises:
        DeviceUnusableError: Warp cannot use the device, or read back other values (one line).
    """
    init_warp()
    try:
        values = wp.zeros(4, dtype=wp.int32, device=name)
        values.fill_(3)
        copied = wp.empty_like(values)
        wp.copy(copied, values)
        got = copied.numpy().tolist()
    except (RuntimeError, ValueError) as error:  # Warp's errors for a device it cannot use
        raise DeviceUnusableError(f"Warp on {name}: {first_line(error)}") from error
    if got != [3, 3, 3, 3]:
        raise DeviceUnusableError(f"Warp on {name}: a fill of 3 read back {got}")


def warmup(device: wp.Device) -> float:
    """Loads (compiling if not cached) every kernel module of this backend on ``device``.

    Returns:
        Seconds taken, host clock (the JIT / module load time, apart from stage times).
    """
    start = time.perf_counter()
    for module in KERNEL_MODULES:
        wp.load_module(module, device=device)
    wp.synchronize_device(device)
    return time.perf_counter() - start


def copy_probe(device: wp.Device, nbytes: int) -> Callable[[], None]:
    """A device-to-device copy of ``nbytes`` bytes between two buffers allocated here."""
    source = wp.zeros(nbytes, dtype=wp.uint8, device=device)
    target = wp.empty(nbytes, dtype=wp.uint8, device=device)
    return lambda: wp.copy(target, source)


def cache_flusher(device: wp.Device, nbytes: int) -> Callable[[], None]:
    """A write of ``nbytes`` bytes of device memory (``Backend.cache_flusher``); on CUDA the
    buffer is allocated outside the mempool, so the peak-memory window does not count it."""
    if device.is_cuda:
        with wp.ScopedMempool(device, False):
            buffer = wp.empty(nbytes, dtype=wp.uint8, device=device)
    else:
        buffer = wp.empty(nbytes, dtype=wp.uint8, device=device)
    return buffer.zero_


@contextlib.contextmanager
def kernel_times(device: wp.Device) -> Iterator[list[tuple[str, float]]]:
    """``Backend.kernel_times``: Warp's activity timing (``wp.timing_begin``: kernels, copies
    and fills) of what the block launches on a CUDA device, (name, device ms) each, read after
    ``wp.timing_end``'s synchronisation; nothing on the CPU, which Warp does not time."""
    times: list[tuple[str, float]] = []
    if not device.is_cuda:
        yield times
        return
    wp.timing_begin(cuda_filter=wp.TIMING_KERNEL | wp.TIMING_MEMCPY | wp.TIMING_MEMSET)
    try:
        yield times
    finally:
        results = wp.timing_end()
    times.extend((result.name, float(result.elapsed)) for result in results
                 if result.device in (None, device))


class CudaEventClock:
    """Marks with CUDA events on the device's current stream; ``elapsed_ms`` waits for the end
    event only."""

    method = "cuda_event"

    def __init__(self, device: str):
        self.device = wp.get_device(device)

    def mark(self) -> wp.Event:
        event = wp.Event(self.device, enable_timing=True)
        self.device.stream.record_event(event)
        return event

    def elapsed_ms(self, start: wp.Event, end: wp.Event) -> float:
        return float(wp.get_event_elapsed_time(start, end))


class MempoolPeak:
    """Peak bytes of a CUDA device's memory pool (``wp.get_mempool_used_mem_high``), with the
    high-water mark reset through the driver's ``cuMemPoolSetAttribute``."""

    def __init__(self, device: str):
        self.device = wp.get_device(device)
        self.valid = self.device.is_cuda and wp.is_mempool_enabled(self.device)

    def peak(self) -> int | None:
        """The high-water mark in bytes since the last reset, or None if not known."""
        if not self.valid:
            return None
        return int(wp.get_mempool_used_mem_high(self.device))

    def in_use(self) -> int | None:
        """The pool's bytes in use now (``wp.get_mempool_used_mem_current``), or None if not
        known."""
        if not self.valid:
            return None
        return int(wp.get_mempool_used_mem_current(self.device))

    def reset(self) -> None:
        """Sets the high-water mark to the current use; marks the peak unknown if the driver
        call is not available."""
        if not self.device.is_cuda:
            return
        self.valid = wp.is_mempool_enabled(self.device) and _reset_used_mem_high(
            self.device.ordinal)


def _reset_used_mem_high(ordinal: int) -> bool:
    try:
        driver = ctypes.CDLL("libcuda.so.1")
    except OSError:
        return False
    cu_device = ctypes.c_int()
    pool = ctypes.c_void_p()
    zero = ctypes.c_uint64(0)
    if driver.cuDeviceGet(ctypes.byref(cu_device), ordinal) != 0:
        return False
    if driver.cuDeviceGetDefaultMemPool(ctypes.byref(pool), cu_device) != 0:
        return False
    return driver.cuMemPoolSetAttribute(pool, _USED_MEM_HIGH, ctypes.byref(zero)) == 0
