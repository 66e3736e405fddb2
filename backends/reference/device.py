"""The reference's one device: the host CPU, through NumPy in float64."""

from __future__ import annotations

import numpy as np

from framework.toolkit import DeviceInfo


def devices() -> list[DeviceInfo]:
    """The host, always present."""
    return [DeviceInfo("cpu", "cpu", f"NumPy {np.__version__}, float64")]
