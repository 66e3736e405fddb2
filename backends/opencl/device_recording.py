"""Recorded command sequences: OpenCL's counterpart of a captured graph.

OpenCL 1.2 and 3.0 have no graph to capture, and an enqueue from Python costs more than the
kernel it starts when its arguments are converted and set again on every call (on an H100, link
creation took 4.68 ms of host time for 0.69 ms of kernels in 68 launches). A ``Recording`` is
made once by running a plan's launches under ``Runtime.recording``: each launch gets its own
kernel object with its arguments set for good, and each fill or copy keeps its buffers. A replay
is then one enqueue per command, nothing converted or allocated.

Allocations made while recording come from the recording's own memory pool. A temporary that
the recorded code frees goes back to that pool and is handed to a later allocation of the same
recording, exactly as the pool did in the live run, and never to anything outside it; the
in-order queue runs a replay's commands in the order they were recorded, so the reuse stays
valid. The pool's memory lives as long as the recording.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any

import numpy as np
import pyopencl as cl
import pyopencl.tools as cl_tools


class Recording:
    """Commands recorded on one in-order ``queue``, enqueued again by ``replay``.

    Attributes:
        pool: the memory pool of the allocations made while recording.
        commands: the recorded enqueues, in order, each a callable of no arguments.
        launches: how many of them are kernel launches.
    """

    def __init__(self, queue: cl.CommandQueue):
        self.queue = queue
        self.pool = cl_tools.MemoryPool(cl_tools.ImmediateAllocator(queue))
        self.commands: list[Callable[[], Any]] = []
        self.launches = 0

    @property
    def nbytes(self) -> int:
        """Device bytes the recording's pool holds (its buffers, freed or not)."""
        return self.pool.managed_bytes

    def launch(self, kernel: cl.Kernel, args: tuple, global_size: int, local_size: int) -> None:
        """Records ``kernel`` (an object of its own, not shared with other launches) with
        ``args`` (converted kernel arguments, set now and kept by the kernel) over
        ``global_size`` work-items in groups of ``local_size``."""
        kernel.set_args(*args)
        self.commands.append(functools.partial(cl.enqueue_nd_range_kernel, self.queue, kernel,
                                               (global_size,), (local_size,)))
        self.launches += 1

    def fill(self, buffer: cl.MemoryObjectHolder, pattern: np.ndarray, nbytes: int) -> None:
        """Records a fill of the first ``nbytes`` of ``buffer`` with ``pattern`` (one element);
        the command keeps the buffer, so its memory is never reused while recording."""
        self.commands.append(functools.partial(cl.enqueue_fill_buffer, self.queue, buffer,
                                               pattern, 0, nbytes))

    def copy(self, dst, src, **kwargs) -> None:
        """Records ``enqueue_copy(queue, dst, src, **kwargs)`` (device or host arrays, kept by
        the command)."""
        self.commands.append(functools.partial(cl.enqueue_copy, self.queue, dst, src, **kwargs))

    def replay(self) -> None:
        """Enqueues every recorded command again, in order (no host read, no wait)."""
        for command in self.commands:
            command()
