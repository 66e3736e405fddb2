"""Torch devices, CUDA-event timing and peak memory."""

from __future__ import annotations

import torch

from framework.core.errors import BackendUnavailableError
from framework.core.stages import DeviceInfo


def present_devices() -> list[DeviceInfo]:
    """``cpu`` and ``cuda:N`` for every visible CUDA device."""
    threads = torch.get_num_threads()
    found = [DeviceInfo("cpu", "cpu", f"torch {torch.__version__}, {threads} threads")]
    if torch.cuda.is_available():
        for index in range(torch.cuda.device_count()):
            name = torch.cuda.get_device_name(index)
            found.append(DeviceInfo(f"cuda:{index}", "gpu", f"{name}, torch {torch.__version__}"))
    return found


def resolve(name: str) -> torch.device:
    """The torch device called ``name``.

    Raises:
        BackendUnavailableError: ``name`` is not one of the present devices; lists them.
    """
    present = [d.name for d in present_devices()]
    if name not in present:
        raise BackendUnavailableError(f"torch: no device {name!r}; present: {present}")
    return torch.device(name)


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
