"""NVIDIA Warp backend: every stage as Warp kernels, float32, on ``cpu`` and ``cuda:N``."""

from backends.warp.backend import WarpBackend

__all__ = ["WarpBackend"]
