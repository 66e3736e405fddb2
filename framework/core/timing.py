"""Clocks the harness uses to time stages; backends supply one, never time themselves."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, Callable, Protocol


class Clock(Protocol):
    """Marks points in a device's stream and measures between them.

    ``method`` names how times are taken (``host_perf_counter``, ``cuda_event``,
    ``opencl_marker``); it is stored with every timing row.
    """

    method: str

    def mark(self) -> Any:
        """Records a point in the stream (does not wait on the device where it can avoid it)."""

    def elapsed_ms(self, start: Any, end: Any) -> float:
        """Milliseconds between two marks; may wait for the second mark to complete."""


class HostClock:
    """``perf_counter`` after a synchronisation: exact on synchronous devices."""

    method = "host_perf_counter"

    def __init__(self, synchronize: Callable[[], None] = lambda: None):
        self._synchronize = synchronize

    def mark(self) -> float:
        self._synchronize()
        return time.perf_counter()

    def elapsed_ms(self, start: float, end: float) -> float:
        return (end - start) * 1e3


@dataclass
class StageTimer:
    """Accumulates per-stage times of one run (a stage may run once per refinement round).

    ``times`` maps stage name -> summed ms, in first-seen order; ``calls`` counts the calls.
    With ``enabled=False`` nothing is marked, so no synchronisation is added.
    """

    clock: Clock
    enabled: bool = True
    _pending: list[tuple[str, Any, Any]] = field(default_factory=list)
    calls: dict[str, int] = field(default_factory=dict)

    def measure(self, stage: object) -> "_Measure":
        return _Measure(self, str(stage))

    def last_end(self) -> Any:
        """The end mark of the stage measured last (None: none yet). Where nothing was issued
        since, it marks the same point of the stream as a new mark would, and costs none (an
        OpenCL marker is an enqueue of about 8 us from Python)."""
        return self._pending[-1][2] if self._pending else None

    def times(self) -> dict[str, float]:
        """Summed ms per stage (resolves the pending marks; may synchronise)."""
        totals: dict[str, float] = {}
        for name, start, end in self._pending:
            totals[name] = totals.get(name, 0.0) + self.clock.elapsed_ms(start, end)
        return totals


class _Measure:
    def __init__(self, timer: StageTimer, name: str):
        self.timer = timer
        self.name = name

    def __enter__(self) -> None:
        if self.timer.enabled:
            self.start = self.timer.clock.mark()

    def __exit__(self, *exc: object) -> None:
        if self.timer.enabled and exc[0] is None:
            end = self.timer.clock.mark()
            self.timer._pending.append((self.name, self.start, end))
            self.timer.calls[self.name] = self.timer.calls.get(self.name, 0) + 1
