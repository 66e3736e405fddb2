"""The trace of a frame being run or captured (``framework.flow.frame_graph``): what its capture
points note, and the calls they make. Apart from ``frame_graph`` so that the caches it guards
(``framework.flow.lru_cache``) can call ``creating`` without an import cycle."""

from __future__ import annotations

from collections.abc import Callable, Hashable, Iterator
from contextlib import contextmanager
from contextvars import ContextVar
from dataclasses import dataclass, field
from typing import Any


@dataclass
class Trace:
    """What one run of a frame issued, as its capture points noted it.

    Attributes:
        inline: the run is being captured: a capture point issues its launches directly (a
            graph cannot be launched into a stream under capture) and must not wait on the
            device.
        keys: the noted keys, in issue order.
        keep: objects the issued work reads or writes (held while a graph of it lives).
        writers: host inputs: ``writer(inputs)`` writes a frame's inputs where the work reads
            them (pinned memory that the graph copies from).
        refused: why this run cannot be captured (None: it can).
    """

    inline: bool = False
    keys: list[Hashable] = field(default_factory=list)
    keep: list[Any] = field(default_factory=list)
    writers: list[Callable[[Any], None]] = field(default_factory=list)
    refused: str | None = None


_TRACE: ContextVar[Trace | None] = ContextVar("frame_trace", default=None)


def current() -> Trace | None:
    """The trace of the frame being run, or None outside a frame."""
    return _TRACE.get()


def inlined() -> bool:
    """Whether a frame is being captured: capture points then issue their launches directly."""
    trace = _TRACE.get()
    return trace is not None and trace.inline


def note(key: Hashable, *keep: Any) -> None:
    """Notes that the running frame issued the work of ``key``, which reads ``keep``'s arrays."""
    trace = _TRACE.get()
    if trace is not None:
        trace.keys.append(key)
        trace.keep.extend(keep)


def host_input(writer: Callable[[Any], None]) -> None:
    """Registers where the running frame reads a host input: a replay calls ``writer(inputs)``
    with its frame's inputs before it launches."""
    trace = _TRACE.get()
    if trace is not None:
        trace.writers.append(writer)


class CaptureRefused(Exception):
    """Raised under a frame's capture where the frame would make a new device object: the
    object's first writes (its upload, its clears) would be recorded into the graph instead of
    run, and the object, kept by its cache, would hold garbage. The capture is dropped and the
    frame runs directly (``FrameGraphs``)."""


def creating(what: str) -> None:
    """Called where a capture point is about to make a new device object (a pooled array, an
    upload slot): raises CaptureRefused while a frame is being captured."""
    if inlined():
        raise CaptureRefused(f"a frame under capture would make {what}")


def refuse(reason: str) -> None:
    """Notes that the running frame did work no graph can hold (it read the device)."""
    trace = _TRACE.get()
    if trace is not None and trace.refused is None:
        trace.refused = reason


@contextmanager
def tracing(trace: Trace) -> Iterator[Trace]:
    """Runs the block as a frame whose capture points note into ``trace``."""
    token = _TRACE.set(trace)
    try:
        yield trace
    finally:
        _TRACE.reset(token)


__all__ = ["CaptureRefused", "Trace", "creating", "current", "host_input", "inlined", "note",
           "refuse", "tracing"]
