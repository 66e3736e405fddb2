"""OpenCL devices by name: ``opencl:<platform>`` or ``opencl:<platform>:<index>``.

The platform part is the platform's name in lower case, first word (``NVIDIA CUDA`` ->
``nvidia``), with the well-known long names shortened (``Portable Computing Language`` ->
``pocl``). A platform with several devices gives each an index suffix (``opencl:nvidia:0``,
``opencl:nvidia:1``); the bare platform name then means index 0.
"""

from __future__ import annotations

import functools
import re
from dataclasses import dataclass

import pyopencl as cl

from framework.core.errors import BackendUnavailableError
from framework.core.stages import DeviceInfo

PREFIX = "opencl"
PLATFORM_ALIASES = {"portable computing language": "pocl"}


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
