"""The devices a test may run on: those whose probe succeeded (``framework.core.probe``), and
why there are none, for skips that name the cause."""

from __future__ import annotations

import pytest

from framework.core import probe
from framework.core.stages import Backend, DeviceInfo, target_label


def _present(cls: type[Backend], kind: str | None) -> list[DeviceInfo]:
    return [device for device in cls.devices() if kind in (None, device.kind)]


def usable(cls: type[Backend], kind: str | None = None) -> list[str]:
    """Names of ``cls``'s present devices (of ``kind``, ``cpu`` or ``gpu``, where given) whose
    probe succeeded, in its order."""
    return [device.name for device in probe.usable(cls, _present(cls, kind))]


def why_none(cls: type[Backend], kind: str | None = None) -> str:
    """Why ``usable(cls, kind)`` is empty: each such device's probe failure, or that none is
    present."""
    rejected = probe.rejected(cls, _present(cls, kind))
    if rejected:
        return "; ".join(f"{target_label(cls.name, name)} cannot be used: {cause}"
                         for name, cause in rejected.items())
    return f"backend {cls.name}: no {kind or ''}{' ' if kind else ''}device present"


def needs_usable(cls: type[Backend]) -> pytest.MarkDecorator:
    """A skip, with ``why_none``, where ``cls`` has no usable device."""
    devices = usable(cls)
    return pytest.mark.skipif(not devices, reason="" if devices else why_none(cls))
