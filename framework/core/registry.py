"""Backend discovery through the ``linkbench.backends`` entry-point group.

First-party backends are registered the same way as third-party plugins (pyproject.toml). A
backend whose module fails to import is kept as *unavailable* with its reason; nothing is hidden.
"""

from __future__ import annotations

import functools
from importlib.metadata import entry_points

from framework.core import probe
from framework.core.errors import BackendUnavailableError, UnknownBackendError
from framework.core.stages import Backend, DeviceInfo

ENTRY_POINT_GROUP = "linkbench.backends"


class BackendEntry:
    """One registered backend: its class, or the reason it cannot be loaded. The module is
    imported the first time ``cls``, ``error`` or ``available`` is asked for, so a command
    that names one backend never imports (nor lets initialise) another backend's library.
    """

    def __init__(self, name: str, target: str, load=None, cls: type[Backend] | None = None,
                 error: str | None = None):
        self.name = name
        self.target = target
        self._load = load
        self._loaded = (cls, error) if load is None else None

    def _result(self) -> tuple[type[Backend] | None, str | None]:
        if self._loaded is None:
            self._loaded = _import(self.name, self.target, self._load)
        return self._loaded

    @property
    def cls(self) -> type[Backend] | None:
        return self._result()[0]

    @property
    def error(self) -> str | None:
        return self._result()[1]

    @property
    def available(self) -> bool:
        return self.cls is not None

    def devices(self) -> list[DeviceInfo]:
        """Devices present for this backend; empty if unavailable or none found."""
        return self.cls.devices() if self.cls is not None else []

    def rejected_devices(self) -> dict[str, str]:
        """Present devices whose probe failed (``framework.core.probe``): name -> cause."""
        return probe.rejected(self.cls, self.devices()) if self.cls is not None else {}


def _import(name: str, target: str, load) -> tuple[type[Backend] | None, str | None]:
    """(class, None) or (None, why) for an entry point's ``load``."""
    try:
        cls = load()
    except Exception as error:  # a plugin's import failure must not hide the others
        return None, f"{type(error).__name__}: {error}"
    if not (isinstance(cls, type) and issubclass(cls, Backend)):
        return None, f"{target} is not a framework.core.stages.Backend subclass"
    missing = missing_stages(cls)
    if missing:   # it could not be made: listed unavailable with what it lacks, never ok
        return None, f"{target} does not implement {len(missing)} stages: {', '.join(missing)}"
    return cls, None


def missing_stages(cls: type[Backend]) -> list[str]:
    """The stages (and other abstract methods) ``cls`` does not implement, sorted."""
    return sorted(getattr(cls, "__abstractmethods__", ()))


@functools.cache
def registry() -> dict[str, BackendEntry]:
    """All registered backends by name (cached); each is imported when first used."""
    found = entry_points(group=ENTRY_POINT_GROUP)
    return {ep.name: BackendEntry(ep.name, ep.value, ep.load)
            for ep in sorted(found, key=lambda ep: ep.name)}


def available_backends() -> dict[str, type[Backend]]:
    """Backends whose module imported, by name."""
    return {name: entry.cls for name, entry in registry().items() if entry.cls is not None}


def get_backend(name: str) -> type[Backend]:
    """The backend class registered as ``name``.

    Raises:
        UnknownBackendError: no such name; the message lists the registered ones.
        BackendUnavailableError: registered but failed to import; the message gives why.
    """
    entries = registry()
    if name not in entries:
        raise UnknownBackendError(f"unknown backend {name!r}; registered: {sorted(entries)}")
    entry = entries[name]
    if entry.cls is None:
        raise BackendUnavailableError(f"backend {name!r} is unavailable: {entry.error}")
    return entry.cls


def resolve_devices(cls: type[Backend], wanted: str = "all") -> list[DeviceInfo]:
    """Usable devices of ``cls`` matching ``wanted``: ``all``, a kind (``cpu``/``gpu``), a
    platform (``opencl``) or a name. A device is usable once its probe succeeded
    (``framework.core.probe``); the caller chose this backend, so devices that all fail it are
    an error, not an empty list.

    Raises:
        BackendUnavailableError: a named device is absent; the message lists those present.
        DeviceUnusableError: every device that matches failed its probe (one line, the cause).
    """
    present = cls.devices()
    if wanted == "all":
        return probe.require(cls, present)
    chosen = [d for d in present if wanted in (d.name, d.kind)]
    if not chosen and ":" not in wanted and wanted not in ("cpu", "gpu"):
        chosen = [d for d in present if d.name.split(":")[0] == wanted]
    if not chosen:
        raise BackendUnavailableError(f"backend {cls.name!r} has no device {wanted!r}; "
                                      f"present: {[d.name for d in present]}")
    return probe.require(cls, chosen)


def pick_device(cls: type[Backend], wanted: str = "all") -> DeviceInfo:
    """The first usable device of ``cls`` that matches ``wanted`` (``resolve_devices``), for a
    command that runs on one device.

    Raises:
        BackendUnavailableError: no device matches (the message lists those present), or none
            is present at all.
        DeviceUnusableError: every device that matches failed its probe.
    """
    chosen = resolve_devices(cls, wanted)
    if not chosen:
        raise BackendUnavailableError(f"backend {cls.name!r} has no device on this machine")
    return chosen[0]


def create_backend(name: str, device: str) -> Backend:
    """An instance of backend ``name`` bound to ``device``: a device name, or a kind (``cpu``,
    ``gpu``) or platform (``opencl``), which picks the first usable device that matches it
    (``pick_device``)."""
    cls = get_backend(name)
    return cls(pick_device(cls, device).name)
