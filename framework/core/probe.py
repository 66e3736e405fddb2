"""Whether a listed device can work: the backend's ``probe`` (``Backend.probe``), run once per
process and device, its verdict cached.

A device is promised (``linkbench backends`` lists it ``ok``, ``device: all`` and kinds put it in
a sweep, the test matrix runs on it) only after its probe succeeded. A device whose probe fails
is left out of sweeps and the matrix with its cause, in one line; asked for by name it is an
error (``DeviceUnusableError``).
"""

from __future__ import annotations

from framework.core.errors import DeviceUnusableError
from framework.core.stages import Backend, DeviceInfo, target_label

#: (backend class, device name) -> None (the probe succeeded) or the one-line cause.
_VERDICTS: dict[tuple[type[Backend], str], str | None] = {}


def first_line(error: BaseException) -> str:
    """The first non-empty line of ``error``'s message, after its type's name unless it is a
    ``DeviceUnusableError`` (whose message is the cause as it should read)."""
    lines = [line.strip() for line in str(error).splitlines() if line.strip()]
    text = lines[0] if lines else "(no message)"
    return text if isinstance(error, DeviceUnusableError) else f"{type(error).__name__}: {text}"


def failure(cls: type[Backend], device: str) -> str | None:
    """None when ``cls.probe(device)`` succeeded, else its cause in one line (``first_line``).
    Probed once per process for each class and device; later calls return the verdict."""
    key = (cls, device)
    if key not in _VERDICTS:
        try:
            cls.probe(device)
            _VERDICTS[key] = None
        except Exception as error:  # any failure of a plugin's probe is the device's verdict,
            _VERDICTS[key] = first_line(error)  # reported in full as its cause, never hidden
    return _VERDICTS[key]


def usable(cls: type[Backend], devices: list[DeviceInfo]) -> list[DeviceInfo]:
    """The devices of ``devices`` whose probe succeeded, in order."""
    return [device for device in devices if failure(cls, device.name) is None]


def rejected(cls: type[Backend], devices: list[DeviceInfo]) -> dict[str, str]:
    """The devices of ``devices`` whose probe failed: device name -> cause."""
    causes = {device.name: failure(cls, device.name) for device in devices}
    return {name: cause for name, cause in causes.items() if cause is not None}


def require(cls: type[Backend], devices: list[DeviceInfo]) -> list[DeviceInfo]:
    """``usable(cls, devices)``, which must not be empty where ``devices`` is not.

    Raises:
        DeviceUnusableError: every device of ``devices`` failed its probe; one line names each
            with its cause.
    """
    kept = usable(cls, devices)
    if devices and not kept:
        causes = "; ".join(f"{target_label(cls.name, name)} cannot be used: {cause}"
                           for name, cause in rejected(cls, devices).items())
        raise DeviceUnusableError(causes)
    return kept


def forget() -> None:
    """Drops every cached verdict (for tests that change what a probe meets)."""
    _VERDICTS.clear()
