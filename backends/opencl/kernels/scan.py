"""Exclusive scan on the device (``scan.cl``): partial sums, one work-group over the partials, the
write. Output has n + 1 elements; the last is the total. Refinement, topology, push-down and
compaction all scan.

Two flavours, chosen per device kind by ``flavour`` (the one place):

- ``chunks`` (CPUs): each work-item walks one contiguous chunk serially, a few chunks per CPU
  thread. On a GPU this is latency-bound: neighbouring work-items read a chunk apart and only
  a few thousand run.
- ``tiled`` (GPUs): reduce-then-scan over tiles of ``local size x TILE_ITEMS`` values, loads
  coalesced across a work-group, each tile scanned in local memory; two launches, the last
  work-group of the reduction scanning the tile sums (its ticket: ``_ticket``).

The environment variable ``LINKBENCH_OPENCL_SCAN`` (``chunks`` or ``tiled``) forces a flavour
on every device; it exists so that the tests can run either flavour on any device.
"""

from __future__ import annotations

import weakref

import numpy as np
import pyopencl as cl

from backends.opencl.device_runtime import DeviceArray, Runtime
from framework.toolkit import Switch

#: Scan variant -> (program, output dtype). See scan.cl.
VARIANTS = {
    "decision": ("scan_decision", np.int64),
    "flag": ("scan_flag", np.int32),
    "count": ("scan_count", np.int32),
}
_VARIANT_OF = {program: variant for variant, (program, _) in VARIANTS.items()}
#: Work-items of the single work-group scanning the partial sums.
PARTIAL_GROUP = 256
#: Most chunks per scan, by device kind: a few per CPU thread, many on a GPU.
MAX_CHUNKS = {"cpu": 256, "gpu": 16384}
#: Fewest elements per chunk.
MIN_CHUNK = {"cpu": 4096, "gpu": 32}
#: The scan flavour of each device kind, and the variable that overrides it.
FLAVOUR = {"cpu": "chunks", "gpu": "tiled"}
FLAVOUR_VARIABLE = "LINKBENCH_OPENCL_SCAN"
SCAN = Switch(FLAVOUR_VARIABLE, ("chunks", "tiled"), FLAVOUR)
#: Work-items of a tile's work-group by device kind (at most the device's and the kernels'
#: limit, a power of two), and the values each work-item loads: a tile is their product.
TILE_LOCAL = {"cpu": 64, "gpu": 256}
TILE_ITEMS = 8
_TILE_LOCAL_CHOSEN: dict[tuple, int] = {}
_TICKETS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def flavour(runtime: Runtime) -> str:
    """``tiled`` or ``chunks``: ``LINKBENCH_OPENCL_SCAN`` where set, else the device kind's.

    Raises:
        ConfigError: the variable holds another value.
    """
    return SCAN.value(runtime.named.kind)


def tile_local_size(runtime: Runtime, variant: str) -> int:
    """Work-items per tile: the kind's ``TILE_LOCAL``, at most the device's and both tile
    kernels' work-group limits, rounded down to a power of two, and halved until the write's
    scratch (2 x that many values of the variant's output type) fits the device's local
    memory. Cached per context, program and build options."""
    program, dtype = VARIANTS[variant]
    key = (runtime.context, program, runtime.programs.options)
    if key not in _TILE_LOCAL_CHOSEN:
        size = runtime.group_size(program, ("scan_tile_sums", "scan_tile_write"),
                                  TILE_LOCAL[runtime.named.kind])
        while size > 1 and 2 * size * np.dtype(dtype).itemsize > runtime.device.local_mem_size:
            size //= 2
        _TILE_LOCAL_CHOSEN[key] = size
    return _TILE_LOCAL_CHOSEN[key]


def tile_size(runtime: Runtime, variant: str) -> int:
    """Values per tile of the tiled flavour."""
    return tile_local_size(runtime, variant) * TILE_ITEMS


def _chunking(runtime: Runtime, n: int) -> tuple[int, int]:
    kind = runtime.named.kind
    chunks = max(1, min(MAX_CHUNKS[kind], -(-n // MIN_CHUNK[kind])))
    chunk = -(-n // chunks)
    return -(-n // chunk), chunk


def exclusive_scan(runtime: Runtime, variant: str, values: DeviceArray, n: int,
                   n_at: DeviceArray | None = None,
                   total_at: DeviceArray | None = None) -> DeviceArray:
    """Exclusive scan of the first ``n`` of ``values``, in the device's ``flavour``.

    Args:
        variant: ``decision`` (char oracle codes -> int64 children << 32 | final), ``flag``
            (char 0/1 -> int32) or ``count`` (int32 -> int32).
        values: (>= n,) on the device, of the variant's input type.
        n: the length; with ``n_at``, the capacity the launches are sized for.
        n_at: int32 (1) on the device: the length, at most ``n`` (fast paths: no host read).
        total_at: (1,) of the output type on the device: receives the total as well.
    Returns:
        (n + 1,) on the device: out[i] = sum of the first i values; out[length] is the total
        (nothing past it is written).

    Raises:
        ConfigError: ``LINKBENCH_OPENCL_SCAN`` names no flavour.
    """
    program, dtype = VARIANTS[variant]
    out = runtime.empty(n + 1, dtype)
    if n == 0:
        runtime.fill(out, 0)
        if total_at is not None:
            runtime.fill(total_at, 0)
        return out
    scan = _tiled if flavour(runtime) == "tiled" else _chunked
    scan(runtime, program, values, n, n_at, total_at, out)
    return out


def _chunked(runtime: Runtime, program: str, values: DeviceArray, n: int,
             n_at: DeviceArray | None, total_at: DeviceArray | None, out: DeviceArray) -> None:
    """The chunks flavour's three launches (one work-item per chunk, serial within it)."""
    chunks, chunk = _chunking(runtime, n)
    partial = runtime.empty(chunks, out.dtype)
    runtime.launch(program, "scan_partials", chunks, values, n, n_at, chunk, partial)
    _scan_partials(runtime, program, partial, chunks, chunk, n, n_at, total_at, out)
    runtime.launch(program, "scan_write", chunks, values, n, n_at, chunk, partial, out)


def _tiled(runtime: Runtime, program: str, values: DeviceArray, n: int,
           n_at: DeviceArray | None, total_at: DeviceArray | None, out: DeviceArray) -> None:
    """The tiled flavour's two launches (one work-group per tile, sized for ``n``): the tile
    sums, scanned by the last work-group to finish, then the write."""
    local = tile_local_size(runtime, _VARIANT_OF[program])
    tile = local * TILE_ITEMS
    tiles = -(-n // tile)
    partial = runtime.empty(tiles, out.dtype)
    itemsize = out.dtype.itemsize
    runtime.launch_groups(program, "scan_tile_sums", tiles, local, values, n, n_at,
                          TILE_ITEMS, partial, out, total_at, _ticket(runtime),
                          cl.LocalMemory(local * itemsize))
    runtime.launch_groups(program, "scan_tile_write", tiles, local, values, n, n_at,
                          TILE_ITEMS, partial, out, cl.LocalMemory(2 * local * itemsize))


def _ticket(runtime: Runtime) -> DeviceArray:
    """The runtime's scan ticket, int32 (1), 0 between launches (``scan_tile_sums`` sets it
    back): a plain buffer made from the host's zero, outside any pool or recording, so every
    recording and live launch of the runtime's one in-order queue shares it."""
    if runtime not in _TICKETS:
        zero = np.zeros(1, np.int32)
        flags = cl.mem_flags.READ_WRITE | cl.mem_flags.COPY_HOST_PTR
        _TICKETS[runtime] = DeviceArray(cl.Buffer(runtime.context, flags, hostbuf=zero),
                                        zero.dtype, 1)
    return _TICKETS[runtime]


def _scan_partials(runtime: Runtime, program: str, partial: DeviceArray, launched: int,
                   chunk: int, n: int, n_at: DeviceArray | None, total_at: DeviceArray | None,
                   out: DeviceArray) -> None:
    """One work-group: ``partial`` becomes its exclusive scan, out[length] (and total_at) the
    total."""
    group = min(PARTIAL_GROUP, runtime.device.max_work_group_size)
    runtime.launch_group(program, "scan_partials_exclusive", group, partial, launched, chunk,
                         out, n, n_at, total_at,
                         cl.LocalMemory(group * out.dtype.itemsize))


def scan_total(runtime: Runtime, scanned: DeviceArray) -> int:
    """The total (last element) of a scan, read to the host (blocking)."""
    return int(runtime.read_item(scanned, scanned.length - 1))
