"""CUDA graphs of eager work keyed by everything it reads and writes (the fused bounce, render).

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

from framework.flow.capture import collector_paused
from framework.flow.recent import Recent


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
    """The graphs of the most recent ``max_graphs`` keys, and the ``max_seen`` keys met once."""

    def __init__(self, max_graphs: int = 4, max_seen: int = 64):
        self.graphs: Recent[tuple[torch.cuda.CUDAGraph, Any]] = Recent(max_graphs)
        self.seen: Recent[bool] = Recent(max_seen)

    def run(self, key: Hashable, device: torch.device, run: Callable[[], Any],
            warm: Callable[[], Any] | None = None) -> Any:
        """``run()``'s result: eagerly for a key met once, else from the key's graph (captured
        now if it has none, after ``warm()``, by default ``run()``)."""
        captured = self.graphs.get(key)
        if captured is None:
            if not self._seen_before(key):
                return run()
            captured = self.graphs.put(key, capture(device, run, warm or run))
        graph, result = captured
        graph.replay()
        return result

    def _seen_before(self, key: Hashable) -> bool:
        """Whether ``key`` came before (then it is captured now); remembers it otherwise."""
        if self.seen.pop(key):
            return True
        self.seen.put(key, True)
        return False
