"""Exclusive scan on the device (``scan.cl``): chunk sums, one work-group over the chunk sums,
chunk-wise write. Output has n + 1 elements; the last is the total. Refinement, topology,
push-down, compaction and the light's level lists all scan."""

from __future__ import annotations

import numpy as np
import pyopencl as cl

from backends.opencl.device_runtime import DeviceArray, Runtime

#: Scan variant -> (program, output dtype). See scan.cl.
VARIANTS = {
    "decision": ("scan_decision", np.int64),
    "flag": ("scan_flag", np.int32),
    "count": ("scan_count", np.int32),
}
#: Work-items of the single work-group scanning the chunk sums.
PARTIAL_GROUP = 256
#: Most chunks per scan, by device kind: a few per CPU thread, many on a GPU.
MAX_CHUNKS = {"cpu": 256, "gpu": 16384}
#: Fewest elements per chunk.
MIN_CHUNK = {"cpu": 4096, "gpu": 32}


def _chunking(runtime: Runtime, n: int) -> tuple[int, int]:
    kind = runtime.named.kind
    chunks = max(1, min(MAX_CHUNKS[kind], -(-n // MIN_CHUNK[kind])))
    chunk = -(-n // chunks)
    return -(-n // chunk), chunk


def exclusive_scan(runtime: Runtime, variant: str, values: DeviceArray, n: int,
                   n_at: DeviceArray | None = None,
                   total_at: DeviceArray | None = None) -> DeviceArray:
    """Exclusive scan of the first ``n`` of ``values``.

    Args:
        variant: ``decision`` (char oracle codes -> int64 children << 32 | final), ``flag``
            (char 0/1 -> int32) or ``count`` (int32 -> int32).
        values: (>= n,) on the device, of the variant's input type.
        n: the length; with ``n_at``, the capacity the launches are sized for.
        n_at: int32 (1) on the device: the length, at most ``n`` (fast paths: no host read).
        total_at: (1,) of the output type on the device: receives the total as well.
    Returns:
        (n + 1,) on the device: out[i] = sum of the first i values; out[length] is the total.
    """
    program, dtype = VARIANTS[variant]
    out = runtime.empty(n + 1, dtype)
    if n == 0:
        zero = np.zeros(1, dtype)
        cl.enqueue_fill_buffer(runtime.queue, out.buffer, zero, 0, zero.nbytes)
        if total_at is not None:
            cl.enqueue_fill_buffer(runtime.queue, total_at.buffer, zero, 0, zero.nbytes)
        return out
    chunks, chunk = _chunking(runtime, n)
    partial = runtime.empty(chunks, dtype)
    runtime.launch(program, "scan_partials", chunks, values, n, n_at, chunk, partial)
    group = min(PARTIAL_GROUP, runtime.device.max_work_group_size)
    runtime.launch_group(program, "scan_partials_exclusive", group, partial, chunks, chunk, out,
                         n, n_at, total_at, cl.LocalMemory(group * np.dtype(dtype).itemsize))
    runtime.launch(program, "scan_write", chunks, values, n, n_at, chunk, partial, out)
    return out


def scan_total(runtime: Runtime, scanned: DeviceArray) -> int:
    """The total (last element) of a scan, read to the host (blocking)."""
    return int(runtime.read_item(scanned, scanned.length - 1))
