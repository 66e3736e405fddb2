"""Torch devices: discovery, synchronisation, CUDA-event timing, peak memory and the copy probe.

Every function but ``devices`` and ``resolve`` takes the backend's torch device first, so that
``TorchBackend`` forwards its device methods here with that device as context.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Callable, Iterator

import torch

from backends.torch import kernels
from framework.toolkit import (BackendUnavailableError, Clock, ConfigError, DeviceInfo,
                               DeviceUnusableError, HostClock,
                               first_line)


CPU_THREADS = 1


def devices() -> list[DeviceInfo]:
    """``cpu`` and ``cuda:N`` for every visible CUDA device."""
    threads = cpu_threads()
    found = [DeviceInfo("cpu", "cpu", f"torch {torch.__version__}, {threads} "
                                      f"thread{'s' if threads > 1 else ''}")]
    if torch.cuda.is_available():
        for index in range(torch.cuda.device_count()):
            name = torch.cuda.get_device_name(index)
            kernels_used = kernels.status(torch.device("cuda", index))
            found.append(DeviceInfo(f"cuda:{index}", "gpu",
                                    f"{name}, torch {torch.__version__}, {kernels_used}"))
    return found


def absent_devices() -> list[str]:
    """Why no CUDA device is listed, where none is."""
    if torch.cuda.is_available():
        return []
    if torch.version.cuda is None:
        return [f"no CUDA device: torch {torch.__version__} is a CPU build"]
    return ["no CUDA device visible (no NVIDIA driver or GPU)"]


def probe(name: str) -> None:
    """Adds one to four integers on device ``name`` and reads them back (a driver that lists
    a GPU it cannot run fails here; Triton's kernels are not compiled, to keep it cheap).

    Raises:
        BackendUnavailableError: no such device.
        DeviceUnusableError: the operation failed or read back other values (one line).
    """
    device = resolve(name)
    try:
        got = (torch.arange(4, device=device) + 1).cpu().tolist()
    except RuntimeError as error:  # CUDA errors (no kernel image, busy, ECC) are RuntimeErrors
        raise DeviceUnusableError(f"torch on {name}: {first_line(error)}") from error
    if got != [1, 2, 3, 4]:
        raise DeviceUnusableError(f"torch on {name}: arange(4) + 1 read back {got}, expected "
                                  "[1, 2, 3, 4]")


def resolve(name: str) -> torch.device:
    """The torch device called ``name``.

    Raises:
        BackendUnavailableError: ``name`` is not one of the present devices; lists them.
    """
    present = [d.name for d in devices()]
    if name not in present:
        raise BackendUnavailableError(f"torch: no device {name!r}; present: {present}")
    return torch.device(name)


THREADS_VARIABLE = "LINKBENCH_TORCH_THREADS"


def cpu_threads() -> int:
    """Torch's intra-op threads on the CPU: ``LINKBENCH_TORCH_THREADS`` where set (a dedicated
    host may give torch its cores), else CPU_THREADS.

    Raises:
        ConfigError: the variable is not an integer of at least 1.
    """
    value = os.environ.get(THREADS_VARIABLE)
    if value is None:
        return CPU_THREADS
    if not value.strip().isdigit() or int(value) < 1:
        raise ConfigError("environment", THREADS_VARIABLE, value, "an integer >= 1")
    return int(value)


def use_cpu_threads(device: torch.device) -> None:
    """On the CPU, sets torch's intra-op threads (process-wide) to ``cpu_threads()``.

    Torch's parallel CPU ops wait at a barrier for every thread of the pool; on a host whose
    cores are also busy with other work each op then waits for a core (measured, 2 cores:
    link creation 0.32 s on one thread against 1.5-1.7 s on two while other jobs ran; 0.29 s
    against 0.32 s on an idle host). The stages' tensors are small enough that one thread
    loses little where the host is idle.
    """
    if device.type == "cpu":
        torch.set_num_threads(cpu_threads())


class CudaEventClock:
    """Times the device's stream with CUDA events (marks do not wait on the device)."""

    method = "cuda_event"

    def __init__(self, device: torch.device):
        self._device = device

    def mark(self) -> torch.cuda.Event:
        event = torch.cuda.Event(enable_timing=True)
        event.record(torch.cuda.current_stream(self._device))
        return event

    def elapsed_ms(self, start: torch.cuda.Event, end: torch.cuda.Event) -> float:
        end.synchronize()
        return float(start.elapsed_time(end))


def synchronize(device: torch.device) -> None:
    """Waits for the work queued on a CUDA device; the CPU runs synchronously."""
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def clock(device: torch.device) -> Clock:
    """CUDA events on a CUDA device, else the host clock."""
    if device.type == "cuda":
        return CudaEventClock(device)
    return HostClock(lambda: synchronize(device))


def peak_memory_bytes(device: torch.device) -> int | None:
    """Peak bytes allocated by torch on a CUDA device since the last reset; None on the CPU."""
    if device.type == "cuda":
        return int(torch.cuda.max_memory_allocated(device))
    return None


def memory_in_use_bytes(device: torch.device) -> int | None:
    """Bytes allocated by torch on a CUDA device now (as ``peak_memory_bytes`` counts them);
    None on the CPU."""
    if device.type == "cuda":
        return int(torch.cuda.memory_allocated(device))
    return None


def reset_peak_memory(device: torch.device) -> None:
    """Starts a new peak-memory window on a CUDA device (nothing on the CPU)."""
    if device.type == "cuda":
        torch.cuda.reset_peak_memory_stats(device)


def copy_probe(device: torch.device, nbytes: int) -> Callable[[], None]:
    """A copy of one ``nbytes`` uint8 tensor into another, both allocated here on ``device``."""
    source = torch.empty(nbytes, dtype=torch.uint8, device=device)
    target = torch.empty_like(source)
    return lambda: target.copy_(source)


def cache_flusher(device: torch.device, nbytes: int) -> Callable[[], None]:
    """A write of one ``nbytes`` uint8 tensor allocated here (``Backend.cache_flusher``); the
    caching allocator counts it, so a cold point's peak memory includes it."""
    buffer = torch.empty(nbytes, dtype=torch.uint8, device=device)
    return buffer.zero_


@contextlib.contextmanager
def kernel_times(device: torch.device) -> Iterator[list[tuple[str, float]]]:
    """``Backend.kernel_times``: torch.profiler's CUDA activity (kernels, copies, fills) of what
    the block launches on a CUDA device, (name, device ms) each, read after a synchronisation;
    nothing on the CPU (its operators are host work, which the harness's clock times)."""
    times: list[tuple[str, float]] = []
    if device.type != "cuda":
        yield times
        return
    from torch.profiler import ProfilerActivity, profile

    with profile(activities=[ProfilerActivity.CUDA]) as profiler:
        yield times
        torch.cuda.synchronize(device)
    times.extend((event.name, event.time_range.elapsed_us() / 1e3)
                 for event in profiler.events() if str(event.device_type).endswith("CUDA"))
