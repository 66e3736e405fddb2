"""Register caps and block sizes of Warp's recode and bin-search kernels, and one planned link
creation for a profiler.

    python reports/gpu/warp_registers.py sweep [DEVICE]
    ncu --clock-control none --profile-from-start off --metrics gpu__time_duration.sum --csv \\
        python reports/gpu/warp_registers.py one ar|iv [DEVICE]

``sweep`` plans AR and IV link creation of the canonical box at 256 bins, A_min 1/1024 (three
fast calls each), then compiles each heavy kernel again with ``cuda_max_registers`` in CAPS
(None: as the backend builds it) and launches it with each block size in BLOCKS over the plan's
own arrays: 20 launches timed with CUDA events, and a check that its outputs equal the plan's.
``one`` runs four fast link creations (planning and capture) and brackets a fifth with
``cuProfilerStart`` / ``cuProfilerStop``, so that a profiler started with
``--profile-from-start off`` sees one replay only. Both need a CUDA device.
"""

from __future__ import annotations

import ctypes
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402
import warp as wp  # noqa: E402

from backends.warp import WarpBackend  # noqa: E402
from backends.warp.kernels import recode as kr  # noqa: E402
from backends.warp.kernels import reduce as kv  # noqa: E402
from framework.core.config import LinkConfig  # noqa: E402
from framework.core.scene import load_scene  # noqa: E402
from framework.core.stages import StageGroup  # noqa: E402
from framework.harness.measure.runs import link_creation  # noqa: E402

CAPS = [None, 128, 96, 80, 64]
BLOCKS = [256, 128, 64, 32]
REPEATS = 20


def _box():
    return load_scene(ROOT / "scenarios" / "scenes" / "cornell_box.yaml")


def planned(device: str, method: str, calls: int = 3):
    """(backend, Warp lowering of the plan) after ``calls`` fast link creations of the box."""
    backend = WarpBackend(device)
    for _ in range(calls):
        link_creation(backend, _box(), LinkConfig(256, 1 / 1024, method), "fast")
    plan = next(iter(backend.fused(StageGroup.LINK_CREATION).cache.plans.values()))
    return backend, plan.lowering


def _variant(kernel, cap):
    if cap is None:
        return kernel
    return wp.kernel(kernel.func, cuda_max_registers=cap, module="unique", enable_backward=False)


def _us(kernel, dim: int, inputs: list, block: int, device: str) -> float:
    """Mean us of one launch over REPEATS, after one untimed launch."""
    wp.launch(kernel, dim=dim, inputs=inputs, device=device, block_dim=block)
    start, end = wp.Event(enable_timing=True), wp.Event(enable_timing=True)
    wp.record_event(start)
    for _ in range(REPEATS):
        wp.launch(kernel, dim=dim, inputs=inputs, device=device, block_dim=block)
    wp.record_event(end)
    wp.synchronize()
    return wp.get_event_elapsed_time(start, end) / REPEATS * 1e3


def sweep_kernel(name: str, kernel, dim: int, inputs: list, outputs: list, device: str) -> None:
    """Prints one line per (cap, block): the mean launch time and whether ``outputs`` came out
    as the plan left them."""
    want = [o.numpy().copy() for o in outputs]
    for cap in CAPS:
        variant = _variant(kernel, cap)
        for block in BLOCKS:
            us = _us(variant, dim, inputs, block, device)
            same = all(np.array_equal(o.numpy(), w) for o, w in zip(outputs, want))
            print(f"{name:22s} cap {str(cap):4s} block {block:3d}: {us:8.1f} us  same {same}",
                  flush=True)


def sweep(device: str) -> None:
    _, ar = planned(device, "ar")
    links, out = ar.final_links, ar.recoded
    sweep_kernel("AR bin_search_recode", kr.bin_search_recode_kernel, links.capacity,
                 [ar.data, links.sender, links.receiver, links.count, ar.tree.compact, out.kind,
                  out.src, out.dst, out.weight, out.dist, out.sender],
                 [out.weight, out.src, out.dst, out.dist], device)
    _, iv = planned(device, "iv")
    links, out = iv.final_links, iv.reduced
    link_dst, sender_bin = iv.scratch[:links.capacity], iv.scratch_offsets[:links.capacity]
    sweep_kernel("IV recode_kept", kv.recode_kept_kernel, out.capacity,
                 [iv.data, links.sender, links.receiver, iv.tree.compact, link_dst, sender_bin,
                  iv.kept_links, out.count, out.kind, out.src, out.dst, out.weight, out.dist,
                  out.sender], [out.weight, out.src, out.dst, out.dist], device)
    sweep_kernel("IV bin_search_minimum", kv.bin_search_minimum_kernel, links.capacity,
                 [iv.data, links.sender, links.receiver, links.count, iv.tree.compact, link_dst,
                  sender_bin, iv.minimum], [link_dst, sender_bin, iv.minimum], device)


def one(device: str, method: str) -> None:
    backend, _ = planned(device, method, calls=4)
    wp.synchronize()
    cuda = ctypes.CDLL("libcuda.so.1")
    cuda.cuProfilerStart()
    link_creation(backend, _box(), LinkConfig(256, 1 / 1024, method), "fast")
    wp.synchronize()
    cuda.cuProfilerStop()


if __name__ == "__main__":
    if sys.argv[1:2] == ["sweep"]:
        sweep(sys.argv[2] if len(sys.argv) > 2 else "cuda:0")
    elif sys.argv[1:2] == ["one"] and len(sys.argv) > 2:
        one(sys.argv[3] if len(sys.argv) > 3 else "cuda:0", sys.argv[2])
    else:
        sys.exit(__doc__)
