"""Device-graph capture: without garbage collection in the middle of it, and on a key's second
use (``SecondUse``).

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
from collections.abc import Callable, Hashable
from contextlib import contextmanager
from typing import Generic, Iterator, TypeVar

from framework.flow.lru_cache import Recent

G = TypeVar("G")
R = TypeVar("R")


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


class SecondUse(Generic[G]):
    """Captures of a backend's work by key, each made on the key's second use and replayed from
    then on: a CUDA graph, or an OpenCL recording, of work whose key holds every address,
    length and scalar it reads and writes, so that a replay works on exactly the arrays it was
    given.

    A key met once runs directly: arrays met once (a staged run's new tree and links, fresh
    buffers) cost no capture, which for a Torch bounce on an H100 took 9.3 ms against 1.5 ms
    run directly. The captures of the ``kept`` most recent keys and the ``seen`` most recent
    keys not captured yet are remembered. ``direct_uses`` (1: capture on the second use) is
    how many uses of a key run directly first: where a capture costs more than a direct run
    and keys often come back only once (OpenCL's bounces within one frame), a later capture
    pays only for keys that keep coming.

    Attributes:
        direct, captured, replayed: how many calls ran directly, captured (and replayed), or
            replayed a capture made before.
    """

    def __init__(self, kept: int = 4, seen: int = 64, direct_uses: int = 1):
        if direct_uses < 1:
            raise ValueError(f"direct_uses: got {direct_uses}, expected at least 1")
        self.captures: Recent[G] = Recent(kept)
        self.seen: Recent[int] = Recent(seen)
        self.direct_uses = direct_uses
        self.direct = self.captured = self.replayed = 0

    def run(self, key: Hashable, direct: Callable[[], R], capture: Callable[[], G],
            replay: Callable[[G], R]) -> R:
        """``direct()`` on ``key``'s first ``direct_uses`` uses; else ``replay(c)`` of the key's
        capture ``c``, made now by ``capture()`` (which must not run the work: ``replay`` does)
        if the key has none."""
        made = self.captures.get(key)
        if made is None:
            uses = self.seen.pop(key) or 0
            if uses < self.direct_uses:
                self.seen.put(key, uses + 1)
                self.direct += 1
                return direct()
            made = self.captures.put(key, capture())
            self.captured += 1
        else:
            self.replayed += 1
        return replay(made)

    def __len__(self) -> int:
        return len(self.captures)


__all__ = ["SecondUse", "collector_paused"]
