"""CUDA graphs of eager work keyed by everything it reads and writes (the fused bounce, direct
and initial light, render).

A key met once runs eagerly: a measurement's fresh arrays bring new addresses every repetition,
and on an H100 capturing each new set of bounce buffers cost 9.3 ms against 1.5 ms eager. Met
a second time, the work is captured after one warm-up run on a side stream (which makes its
constant tables and warms the allocator) and replayed from then on; a replay returns the
tensors the capture returned, overwritten in place.
"""

from __future__ import annotations

from collections.abc import Callable, Hashable
from typing import Any

import torch

from framework.toolkit import SecondUse, collector_paused


def capture(device: torch.device, run: Callable[[], Any],
            warm: Callable[[], Any]) -> tuple[torch.cuda.CUDAGraph, Any]:
    """``warm()`` on a side stream of ``device``, then ``run()`` captured: (graph, what the
    capture returned). The graph has not run yet."""
    stream = torch.cuda.Stream(device)
    stream.wait_stream(torch.cuda.current_stream(device))
    with torch.cuda.stream(stream):
        warm()
    torch.cuda.current_stream(device).wait_stream(stream)
    graph = torch.cuda.CUDAGraph()
    with collector_paused(), torch.cuda.graph(graph):
        result = run()
    return graph, result


class Graphs:
    """The graphs of the most recent ``max_graphs`` keys, each captured on its key's second use
    (``framework.flow.capture.SecondUse``: ``uses`` counts direct runs, captures, replays)."""

    def __init__(self, max_graphs: int = 4, max_seen: int = 64):
        self.uses: SecondUse[tuple[torch.cuda.CUDAGraph, Any]] = SecondUse(max_graphs, max_seen)

    def run(self, key: Hashable, device: torch.device, run: Callable[[], Any],
            warm: Callable[[], Any] | None = None) -> Any:
        """``run()``'s result: eagerly for a key met once, else from the key's graph (captured
        now if it has none, after ``warm()``, by default ``run()``)."""
        return self.uses.run(key, run, lambda: capture(device, run, warm or run), _replay)

    def __len__(self) -> int:
        return len(self.uses)


def captures_on(device: torch.device) -> bool:
    """Whether work on ``device`` runs through graphs (CUDA; the CPU runs it eagerly)."""
    return device.type == "cuda"


def addresses(tensors) -> tuple:
    """The (address, shape) of each tensor (None stays None): what a graph's key holds of the
    tensors it reads and writes."""
    return tuple(None if t is None else (t.data_ptr(), tuple(t.shape)) for t in tensors)


def _replay(captured: tuple[torch.cuda.CUDAGraph, Any]) -> Any:
    graph, result = captured
    graph.replay()
    return result
