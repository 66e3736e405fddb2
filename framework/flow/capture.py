"""Device-graph capture without garbage collection in the middle of it.

While a stream is being captured (``wp.ScopedCapture``, ``torch.cuda.graph``) no other CUDA call
may synchronise or free on the device. Python's collector may run at any allocation and call
the destructor of an unreachable object of another library, a ``torch.cuda.CUDAGraph`` of an
earlier point for example, whose ``reset`` is such a call: the capture then fails
("operation not permitted when stream is capturing"). Pausing the collector for the capture
keeps one backend's garbage out of another's graph; it is collected after. (A full collection
before each capture cost a dynamic frame, which captures anew, 0.5 s on an H100.)
"""

from __future__ import annotations

import gc
from contextlib import contextmanager
from typing import Iterator


@contextmanager
def collector_paused() -> Iterator[None]:
    """Pauses the garbage collector until the block ends (then restored as it was)."""
    enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if enabled:
            gc.enable()


__all__ = ["collector_paused"]
