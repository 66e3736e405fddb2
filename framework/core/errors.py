"""Errors raised by linkbench: each names where the bad value came from."""

from __future__ import annotations

from pathlib import Path


class LinkbenchError(Exception):
    """Base class of every error linkbench raises on purpose."""


class ConfigError(LinkbenchError, ValueError):
    """A scene, scenario or parameter value is malformed.

    Args:
        source: the file (or "command line") the value came from.
        key: dotted path of the offending key, e.g. ``faces[3].u``.
        observed: what was found.
        expected: what was expected instead.
    """

    def __init__(self, source: str | Path, key: str, observed: object, expected: str):
        self.source = str(source)
        self.key = key
        self.observed = observed
        self.expected = expected
        super().__init__(f"{self.source}: {key}: got {observed!r}, expected {expected}")


class BackendUnavailableError(LinkbenchError, RuntimeError):
    """A backend is registered but cannot be used (failed import, missing device)."""


class DeviceUnusableError(BackendUnavailableError):
    """A device is present but cannot run the backend: its compiler or driver fails (the
    backend's ``probe``, or a build during a run). The message is one line with the cause, in
    the compiler's or driver's own words where it gave any."""


class StorageUnsupportedError(LinkbenchError, ValueError):
    """A configuration asks for a light storage its backend does not keep."""


class UnknownBackendError(LinkbenchError, ValueError):
    """No backend of that name is registered; the message lists the registered ones."""


class ResultsError(LinkbenchError, ValueError):
    """A results directory or file is malformed or incomplete."""


class ScaleWarning(UserWarning):
    """A scene's sizes differ by orders of magnitude (a face of 1 cm in a scene of 100 km): the
    plane tolerance of a pair with a large face (1e-5 of the pair's box) dwarfs a small face on
    every backend, and the float32 kernels resolve small faces poorly. The message names the
    scene file, the two faces and their pair's tolerance."""
