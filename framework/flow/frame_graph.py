"""A whole frame of a moving scene replayed as one device graph: posing, link creation, direct
light, K bounces, render and tone map, and the copies of the pixels and the link-creation
status to the host.

Each stage of a fast frame already replays its own graph (a plan's, a light stage's, the
render's). ``FrameGraphs`` captures the frame's work once more, in one graph, with every one of
those sub-graphs issued inline: the host then issues one graph launch per frame instead of one
per stage, and the device runs the frame without a gap between stages.

What makes this safe is the frame's ``Trace``. Every capture point of a backend (a sub-graph
runner, a plan's replay, the posing) notes, while a frame runs, the key of the work it issues
(``note``): the addresses, lengths and scalars it launches with. A frame's key (the rest scene,
camera, bounces and so on, ``FrameGraphs.run``) is captured on its second use only if that
use's trace equals the trace of the use before it, run directly: the graph then holds exactly
the launches a direct run of the frame would issue, on the same arrays. The objects a capture
point notes are kept alive with the graph, so no array it reads is freed and reallocated under
it. What a frame reads from the host (the poses) goes through pinned memory that the graph
copies from: each capture point that reads a host input registers its writer
(``host_input``), and a replay writes the new frame's inputs there before the launch.

A frame whose work cannot be captured (a link creation that reads its counts to the host:
no plan yet, a staged mode) says so (``refuse``); its key's next use then runs directly too.
A capture that would make a new device object (a cache miss: a new upload slot, light state,
canvas) stops at once (``creating`` raises ``CaptureRefused``), since the object's first writes
would go into the graph rather than run; the frame then runs directly.
"""

from __future__ import annotations

from collections.abc import Callable, Hashable
from dataclasses import dataclass
from typing import Any, Generic, TypeVar

from framework.flow.frame_trace import (CaptureRefused, Trace, creating, current, host_input,
                                        inlined, note, refuse, tracing)
from framework.flow.lru_cache import Recent

G = TypeVar("G")
R = TypeVar("R")


class Same:
    """A part of a key equal only to a key part of the same object (compared by identity, held
    while the key is): the rest scene a frame is posed from, which compares its arrays."""

    __slots__ = ("value",)

    def __init__(self, value: Any):
        self.value = value

    def __hash__(self) -> int:
        return id(self.value)

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Same) and other.value is self.value


@dataclass
class FrameGraph(Generic[G, R]):
    """A captured frame: its graph, the result its capture returned (the same objects every
    replay: their arrays are the graph's), its trace's host-input writers and kept objects."""

    graph: G
    result: R
    writers: list[Callable[[Any], None]]
    keep: list[Any]


class FrameGraphs(Generic[G]):
    """Frames by key, each captured in one graph on its key's second use (``run``).

    Args:
        capture: ``capture(issue)`` -> the backend's graph of the work ``issue()`` makes, not
            run (a CUDA graph; every capture point inlined, ``inlined()``).
        launch: ``launch(graph)`` enqueues a replay.
        finished: ``finished()`` waits until the last launch has run (so that its host inputs
            may be written again).
        kept: how many frame graphs to keep (least recently used dropped first).

    Attributes:
        direct, captured, replayed: runs of each kind; ``refused`` maps a key to why its last
            direct run was not captured after it (its trace's ``refused``, or ``differs`` where
            the capture's trace differed from the run's before it).
    """

    def __init__(self, capture: Callable[[Callable[[], Any]], G], launch: Callable[[G], None],
                 finished: Callable[[], None], kept: int = 2):
        self._capture, self._launch, self._finished = capture, launch, finished
        self.graphs: Recent[FrameGraph] = Recent(kept)
        self.traces: Recent[list] = Recent(4 * kept)
        self.refused: dict[Hashable, str] = {}
        self.direct = self.captured = self.replayed = 0

    def run(self, key: Hashable, issue: Callable[[], R], inputs: Any) -> R:
        """The result of the frame ``issue()`` issues (its work enqueued, not waited for).

        ``key`` holds everything the frame's host code chooses its arrays from, besides the
        backend's caches (which the traces check). Its first use runs ``issue()`` directly; its
        second captures it and, if the capture's trace equals the first use's, replays the graph
        (this and every later use; else it runs directly again). ``inputs`` (the frame's poses)
        go to the trace's host-input writers before each replay.
        """
        made = self.graphs.get(key)
        if made is None:
            before = self.traces.pop(key)
            made = None if before is None else self._captured(key, issue, before)
            if made is None:
                return self._direct(key, issue)
            self.graphs.put(key, made)
            self.captured += 1
        self._finished()
        for writer in made.writers:
            writer(inputs)
        self._launch(made.graph)
        self.replayed += 1
        return made.result

    def _direct(self, key: Hashable, issue: Callable[[], R]) -> R:
        """``issue()`` run directly, its trace's keys kept for the key's next use unless the run
        refused. (Its objects are not kept: a scene held past its frame would make the next
        frame take other arrays.)"""
        trace = Trace()
        with tracing(trace):
            result = issue()
        self.direct += 1
        if trace.refused is not None:
            self.refused[key] = trace.refused
        else:
            self.traces.put(key, trace.keys)
        return result

    def _captured(self, key: Hashable, issue: Callable[[], R], before: list) -> FrameGraph | None:
        """The graph of ``issue()`` (not run) with the result its capture returned, or None
        where its trace differs from ``before`` (the direct run's keys): the key then runs
        directly again."""
        trace = Trace(inline=True)
        results = []
        try:
            with tracing(trace):
                graph = self._capture(lambda: results.append(issue()))
        except CaptureRefused as refused:
            self.refused[key] = str(refused)
            return None
        if trace.refused is not None or trace.keys != before:
            self.refused[key] = trace.refused or "differs"
            return None
        return FrameGraph(graph, results[0], trace.writers, trace.keep)

    def forget(self, key: Hashable) -> None:
        """Drops ``key``'s graph and trace (its plan was regrown: the next frames capture anew)."""
        self.graphs.pop(key)
        self.traces.pop(key)
        self.refused.pop(key, None)

    def __len__(self) -> int:
        return len(self.graphs)


__all__ = ["CaptureRefused", "FrameGraph", "FrameGraphs", "Same", "Trace", "creating", "current",
           "host_input", "inlined", "note", "refuse", "tracing"]
