"""pytest-benchmark: register caps and block sizes of Warp's heaviest link-creation kernels over a
plan's own arrays, and one planned link creation for a profiler. CUDA only.

Skipped by the default ``pytest`` run (``--benchmark-skip`` in pyproject) and without a usable
CUDA device. Run the sweep with

    pytest tests/benchmarks/test_warp_registers.py --benchmark-only -s -k sweep

It plans AR and IV link creation of the canonical box at 256 bins, A_min 1/1024 (three fast
calls each), then compiles each kernel of ``KERNELS`` again with ``cuda_max_registers`` in
``CAPS`` (None: as the backend builds it) and launches it with each block size in ``BLOCKS``
over the plan's arrays, as the plan's lowering does (``backends/warp/fast_creation.py``).
pytest-benchmark times one launch and its synchronisation; ``extra_info["cuda_event_us"]`` (and
the line printed with ``-s``) is the mean of ``REPEATS`` launches timed with CUDA events. Each
variant must leave the kernel's outputs as the plan left them.

``test_one_planned_link_creation`` (``one_link_creation``) runs four fast link creations
(observation, plan and capture) and brackets a fifth with ``cuProfilerStart`` /
``cuProfilerStop``, so that a profiler started with ``--profile-from-start off`` sees one replay:

    ncu --clock-control none --profile-from-start off --metrics gpu__time_duration.sum --csv \\
        python -m pytest tests/benchmarks/test_warp_registers.py --benchmark-only -s -k "one and iv"
"""

from __future__ import annotations

import ctypes
import functools
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import pytest

wp = pytest.importorskip("warp")

from backends.warp import WarpBackend  # noqa: E402
from backends.warp.kernels import recode as kr  # noqa: E402
from backends.warp.kernels import reduce as kv  # noqa: E402
from framework.core.config import LinkConfig  # noqa: E402
from framework.core.geometry import SceneGeometry  # noqa: E402
from framework.core.stages import StageGroup  # noqa: E402
from framework.flow.pipeline import create_links, untimed  # noqa: E402
from tests.conftest import cornell_box  # noqa: E402
from tests.devices import usable, why_none  # noqa: E402

CAPS = [None, 128, 96, 80, 64]
BLOCKS = [256, 128, 64, 32]
REPEATS = 20
CONFIG = {"bins": 256, "a_min": 1 / 1024}
CUDA = usable(WarpBackend, "gpu")
pytestmark = pytest.mark.skipif(not CUDA, reason="" if CUDA else why_none(WarpBackend, "gpu"))


@dataclass(frozen=True)
class Launch:
    """A kernel's launch as a plan's lowering issues it: ``dim`` threads over ``inputs`` (the
    plan's device arrays and scalars), of which ``outputs`` are the arrays it writes."""

    dim: int
    inputs: list
    outputs: list


def plan_box(device: str, method: str, calls: int = 3) -> tuple[WarpBackend, Any, Any]:
    """(backend, uploaded scene, the Warp lowering of its cached link-creation plan) after
    ``calls`` fast link creations of the canonical box at 256 bins, A_min 1/1024 (``method``
    ``ar`` or ``iv``) on ``device`` (``cuda:N``)."""
    backend = WarpBackend(device)
    config = LinkConfig(CONFIG["bins"], CONFIG["a_min"], method)
    geometry = SceneGeometry.build(cornell_box(), config)
    timer = untimed(backend)
    scene = create_links(backend, geometry, timer, "fast").scene
    for _ in range(calls - 1):
        create_links(backend, geometry, timer, "fast", scene)
    backend.synchronize()
    plan = backend.fused(StageGroup.LINK_CREATION).cached(scene)
    return backend, scene, plan.lowering


def _ar_recode(ar: Any) -> Launch:
    links, out = ar.final_links, ar.recoded
    return Launch(links.capacity,
                  [ar.data, links.sender, links.receiver, links.count, ar.tree.compact,
                   out.kind, out.src, out.dst, out.weight, out.dist, out.sender],
                  [out.weight, out.src, out.dst, out.dist])


def _iv_recode_kept(iv: Any) -> Launch:
    links, out = iv.final_links, iv.reduced
    return Launch(out.capacity,
                  [iv.data, links.sender, links.receiver, iv.tree.compact, iv.scratch,
                   iv.scratch_offsets, iv.kept_links, out.count, out.kind, out.src, out.dst,
                   out.weight, out.dist, out.sender],
                  [out.weight, out.src, out.dst, out.dist])


def _iv_bin_search_minimum(iv: Any) -> Launch:
    links = iv.final_links
    return Launch(links.capacity,
                  [iv.data, links.sender, links.receiver, links.count, iv.tree.compact,
                   iv.scratch, iv.scratch_offsets, iv.minimum],
                  [iv.scratch, iv.scratch_offsets, iv.minimum])


#: name -> (method of the plan, kernel, its launch over the plan's lowering)
KERNELS: dict[str, tuple[str, Any, Callable[[Any], Launch]]] = {
    "AR bin_search_recode": ("ar", kr.bin_search_recode_kernel, _ar_recode),
    "IV recode_kept": ("iv", kv.recode_kept_kernel, _iv_recode_kept),
    "IV bin_search_minimum": ("iv", kv.bin_search_minimum_kernel, _iv_bin_search_minimum),
}


@functools.cache
def _planned(device: str, method: str) -> Any:
    return plan_box(device, method)


@functools.cache
def planned_launch(device: str, name: str) -> tuple[Launch, list[np.ndarray]]:
    """The launch of kernel ``name`` (``KERNELS``) over its plan's arrays, and its outputs as
    the plan left them (host copies, taken before any variant runs)."""
    method, _, build = KERNELS[name]
    launch = build(_planned(device, method)[2])
    return launch, [output.numpy().copy() for output in launch.outputs]


@functools.cache
def variant(name: str, cap: int | None) -> Any:
    """Kernel ``name`` compiled with at most ``cap`` registers a thread (None: as built)."""
    kernel = KERNELS[name][1]
    if cap is None:
        return kernel
    return wp.kernel(kernel.func, cuda_max_registers=cap, module="unique", enable_backward=False)


def cuda_event_us(kernel: Any, launch: Launch, block: int, device: str) -> float:
    """Mean us of one launch over REPEATS back-to-back launches (CUDA events), after one."""
    def run() -> None:
        wp.launch(kernel, dim=launch.dim, inputs=launch.inputs, device=device, block_dim=block)
    run()
    start, end = wp.Event(device, enable_timing=True), wp.Event(device, enable_timing=True)
    wp.record_event(start)
    for _ in range(REPEATS):
        run()
    wp.record_event(end)
    wp.synchronize_device(device)
    return wp.get_event_elapsed_time(start, end) / REPEATS * 1e3


@pytest.mark.parametrize("block", BLOCKS)
@pytest.mark.parametrize("cap", CAPS, ids=lambda cap: f"cap{cap}")
@pytest.mark.parametrize("name", list(KERNELS))
def test_sweep(benchmark, name, cap, block):
    device = CUDA[0]
    launch, want = planned_launch(device, name)
    kernel = variant(name, cap)

    def launch_and_wait() -> None:
        wp.launch(kernel, dim=launch.dim, inputs=launch.inputs, device=device, block_dim=block)
        wp.synchronize_device(device)

    benchmark.pedantic(launch_and_wait, rounds=REPEATS, iterations=1, warmup_rounds=1)
    us = cuda_event_us(kernel, launch, block, device)
    print(f"{name:22s} cap {str(cap):4s} block {block:3d}: {us:8.1f} us", flush=True)
    benchmark.extra_info.update({"kernel": name, "cap": cap, "block": block, "device": device,
                                 "cuda_event_us": us, "threads": launch.dim})
    for output, expected in zip(launch.outputs, want):
        assert np.array_equal(output.numpy(), expected), f"{name} cap {cap} block {block}"


def one_link_creation(device: str, method: str) -> None:
    """Four fast link creations of the box (observation, plan, capture, replay), then a fifth
    bracketed by ``cuProfilerStart`` / ``cuProfilerStop`` for a profiler started with
    ``--profile-from-start off``."""
    backend, scene, _ = plan_box(device, method, calls=4)
    cuda = ctypes.CDLL("libcuda.so.1")
    cuda.cuProfilerStart()
    create_links(backend, scene.geometry, untimed(backend), "fast", scene)
    backend.synchronize()
    cuda.cuProfilerStop()


@pytest.mark.parametrize("method", ["ar", "iv"])
def test_one_planned_link_creation(benchmark, method):
    benchmark.pedantic(one_link_creation, args=(CUDA[0], method), rounds=1, iterations=1)
    benchmark.extra_info.update({"method": method, "device": CUDA[0]})
