"""Repetitions of a timed run and the tidy timing rows they make, shared by the link-creation
(``framework.harness.measure.point``) and light (``framework.harness.measure.light``) measurements."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from framework.core.stages import Backend, StageGroup
from framework.harness.sweep.scenario import Measure

LINK_CREATION = str(StageGroup.LINK_CREATION)
HOST_TIMING = "host_perf_counter"
Row = dict[str, Any]


def relative_iqr(samples: list[float] | np.ndarray) -> float:
    """Interquartile range over median (linear interpolation, as pandas' ``quantile``).

    Returns:
        0.0 for fewer than two samples, +inf when the median is 0 and the IQR is not.
    """
    values = np.asarray(samples, dtype=float)
    if values.size < 2:
        return 0.0
    q1, median, q3 = np.percentile(values, [25, 50, 75])
    spread = float(q3 - q1)
    if median == 0:
        return 0.0 if spread == 0 else float("inf")
    return spread / float(median)


def enough_repeats(totals: list[float], measure: Measure) -> bool:
    """Whether the repetitions of one mode may stop.

    Args:
        totals: measured ms of the total (link creation, or ITK) of each repetition so far.
    Returns:
        True once ``max_repeats`` are done, or once ``repeats`` runs and ``min_time_s`` of
        measured time are done and the relative IQR is at most ``noise`` (when set).
    """
    if len(totals) >= measure.max_repeats:
        return True
    if len(totals) < measure.repeats or sum(totals) < measure.min_time_s * 1e3:
        return False
    return measure.noise is None or relative_iqr(totals) <= measure.noise


def repeat(run: Callable[[], dict[str, float]], measure: Measure, total: str,
           before: Callable[[], None] | None = None) -> list[dict[str, float]]:
    """Calls ``run`` (one timed repetition: stage -> ms) until ``enough_repeats``; ``before``
    (untimed, e.g. a cache flush) before each call."""
    samples: list[dict[str, float]] = []
    while not enough_repeats([s[total] for s in samples], measure):
        if before is not None:
            before()
        samples.append(run())
    return samples


def rows_of(times: dict[str, float], mode: str, phase: str, repetition: int, method: str,
            moved: dict[str, int | None] | None = None, cache: str = "warm") -> list[Row]:
    """Timing rows of one run; ``moved`` gives the bytes of the stages that know them;
    ``cache`` is ``cold`` where the device's cache was flushed before the run."""
    moved = moved or {}
    return [{"mode": mode, "phase": phase, "repetition": repetition, "stage": stage, "ms": ms,
             "timing": method, "bytes": moved.get(stage), "cache": cache}
            for stage, ms in times.items()]


FLUSH_BYTES = 256 * 2 ** 20  # over five times an H100's or H200's 50 MB L2


@dataclass(frozen=True)
class CacheControl:
    """How repetitions treat the device's cache: ``state`` is what the rows record, ``before``
    flushes the cache and synchronises (None when warm), ``note`` says why a cold request
    could not be met."""

    state: str = "warm"
    before: Callable[[], None] | None = None
    note: str | None = None


def cache_control(backend: Backend, measure: Measure) -> CacheControl:
    """The cache treatment ``measure.cache`` asks for, as far as ``backend`` can give it.

    Call it before the point's peak-memory window opens: the flush buffer is allocated here.
    """
    if measure.cache != "cold":
        return CacheControl()
    flush = backend.cache_flusher(FLUSH_BYTES)
    if flush is None:
        return CacheControl(note=f"cache: cold asked, but {backend.name} cannot flush the cache "
                                 f"of {backend.device}; measured warm")

    def before() -> None:
        flush()
        backend.synchronize()
    return CacheControl("cold", before)
