"""CUDA graphs of this backend's launch sequences, captured once per key and replayed.

A light stage, the fused bounce or the render issues the same launches frame after frame on the
same arrays (pooled light states, the plan's tree and links, scene arrays refilled in place).
On CUDA such a sequence is captured in a graph the second time its key is seen and replayed
after that: one ``wp.capture_launch`` instead of a Python ``wp.launch`` (and memsets) per
kernel. The first time it runs directly, so arrays met once (a staged run's new tree and links)
cost no capture. A key holds every device address, array length and scalar the launches were
issued with (``arrays_key`` and the objects' ``graph_key``), so a replay reads exactly the
arrays it was given. On the CPU the launches always run directly.

A frame of a moving scene may be captured whole (``framework.flow.frame_graph``, ``FrameCapture``
below): each run then notes its key to the frame's trace and, while the frame is being captured,
issues its launches inline (a graph cannot be launched into a stream under capture).
"""

from __future__ import annotations

from collections.abc import Callable, Hashable

import warp as wp

from framework.toolkit import SecondUse, collector_paused, frame_graph


def arrays_key(*arrays: wp.array | None) -> tuple:
    """(address, length) of each array (None stays None): what a captured launch reads."""
    return tuple(None if a is None else (a.ptr, a.size) for a in arrays)


class Graphs:
    """Captured graphs by key (``framework.flow.capture.SecondUse``: captured on a key's second
    use), the most recent ``size`` kept.

    Args:
        size: how many graphs to keep (least recently used dropped first).
    """

    def __init__(self, size: int):
        self.uses: SecondUse[object] = SecondUse(kept=size)

    def run(self, device: str, key: Hashable, issue: Callable[[], None]) -> None:
        """Runs the launches ``issue()`` makes on ``device``: on CUDA by replaying the graph
        of ``key`` (captured from ``issue()`` on the key's second use; the first runs them
        directly), on the CPU directly.

        Args:
            device: Warp device name of every launch ``issue`` makes.
            key: everything the launches depend on (addresses, lengths, scalars).
            issue: makes the launches; allocates nothing and reads nothing to the host.
        """
        frame_graph.note(key, issue)  # the closure holds the arrays the launches read
        if frame_graph.inlined() or not wp.get_device(device).is_cuda:
            issue()
            return
        self.uses.run(key, issue, lambda: _captured(device, issue),
                      lambda graph: wp.capture_launch(graph))

    def __len__(self) -> int:
        return len(self.uses)


def _captured(device: str, issue: Callable[[], object]) -> object:
    """The graph of ``issue()``'s launches on ``device`` (captured, not run)."""
    with collector_paused(), wp.ScopedCapture(device=device) as capture:
        issue()
    return capture.graph


class FrameCapture:
    """The primitives of ``FrameGraphs`` on one CUDA device: capture, launch, and the wait for
    the last launch (an event recorded after it)."""

    def __init__(self, device: str):
        self.device = device
        self.launched = wp.Event(device)

    def capture(self, issue: Callable[[], object]) -> object:
        return _captured(self.device, issue)

    def launch(self, graph: object) -> None:
        wp.capture_launch(graph)
        wp.record_event(self.launched)

    def finished(self) -> None:
        wp.synchronize_event(self.launched)


def frame_graphs(device: str) -> frame_graph.FrameGraphs | None:
    """New frame graphs on ``device`` (CUDA), or None on the CPU (no graphs there)."""
    if not wp.get_device(device).is_cuda:
        return None
    primitives = FrameCapture(device)
    return frame_graph.FrameGraphs(primitives.capture, primitives.launch, primitives.finished)
