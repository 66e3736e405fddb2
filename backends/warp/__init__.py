"""NVIDIA Warp backend: every stage as Warp kernels, float32, on ``cpu`` and ``cuda:N``."""

import warp as _wp

# Before any module is built: no banner, no per-module load lines (warnings still shown).
_wp.config.quiet = True
_wp.config.log_level = _wp.LOG_WARNING

from backends.warp.backend import WarpBackend

__all__ = ["WarpBackend"]
