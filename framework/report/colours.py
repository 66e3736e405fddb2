"""One colour per backend, for every chart (matplotlib and plotly alike), and the axis rules
every logarithmic chart follows.

A backend keeps its colour on every page and in every chart; its devices differ by line style
(matplotlib) or bar pattern (plotly), never by colour. A backend not named here (a plugin) gets
a colour of the spare palette chosen by a digest of its name, so it too is the same
everywhere. The paper's GTX 260 is black; an errored point is drawn as a red cross.
"""

from __future__ import annotations

import math
import zlib
from collections.abc import Iterable

BACKEND_COLOURS = {"reference": "#7f7f7f", "warp": "#2ca02c", "torch": "#ff7f0e",
                   "opencl": "#1f77b4"}
SPARE_COLOURS = ("#9467bd", "#8c564b", "#e377c2", "#17becf", "#bcbd22", "#d62728")
PAPER_COLOUR = "#000000"
ERROR_COLOUR = "#d62728"
ERROR_MARKER = "x"  # matplotlib and plotly both name the cross so
_DASHES = ("-", "--", ":", "-.")
_PATTERNS = ("", "/", ".", "x")


def backend_colour(backend: str) -> str:
    """The colour (``#rrggbb``) of ``backend`` in every chart."""
    if backend in BACKEND_COLOURS:
        return BACKEND_COLOURS[backend]
    return SPARE_COLOURS[zlib.crc32(backend.encode()) % len(SPARE_COLOURS)]


def device_rank(device: str, devices: Iterable[str]) -> int:
    """The place of ``device`` among a backend's ``devices`` (sorted; 0 for the first), which
    picks its line style or bar pattern."""
    ordered = sorted(set(devices))
    return ordered.index(device) if device in ordered else 0


def device_dash(rank: int) -> str:
    """matplotlib's line style of a backend's ``rank``-th device."""
    return _DASHES[rank % len(_DASHES)]


def device_pattern(rank: int) -> str:
    """plotly's bar pattern shape of a backend's ``rank``-th device (none for the first)."""
    return _PATTERNS[rank % len(_PATTERNS)]


def decades(values: Iterable[float]) -> tuple[int, int] | None:
    """The whole decades (log10 of the lower and upper bound) a log axis spans to show every
    positive value of ``values``, at least one decade; None where no value is positive and
    finite."""
    positive = [float(v) for v in values
                if v is not None and math.isfinite(float(v)) and float(v) > 0]
    if not positive:
        return None
    low = math.floor(math.log10(min(positive)))
    high = math.ceil(math.log10(max(positive)))
    return low, max(high, low + 1)


__all__ = ["BACKEND_COLOURS", "ERROR_COLOUR", "ERROR_MARKER", "PAPER_COLOUR", "backend_colour",
           "decades", "device_dash", "device_pattern", "device_rank"]
