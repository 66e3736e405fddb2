"""Warp device code of this backend, one module per stage module it serves (``kernels.refine``
for ``refine``, ``kernels.light`` for ``light`` ...); the ``wp.func`` patch geometry they share
is ``backends.warp.patch``. Each module is one Warp module, loaded by ``device.prepare``."""

from __future__ import annotations

import inspect

import warp as wp

#: Register caps per thread of the kernels that take the form factor and of those that only
#: run the bin search. Uncapped, the compiler gave them 148 and 90 registers, so a block of 256
#: threads left one block (8 warps) or two on an H100 multiprocessor. On an H100 at 256 bins,
#: A_min 1/1024 (reports/gpu/h100-2026-12-22/registers), AR's bin search and recode took
#: 140 us capped at 128 against 214 us uncapped, IV's recode of its kept links 70.9 us against
#: 105 us, and IV's bin search with the minimum 51.2 us at 80 against 60.3 us. Fewer registers
#: were slower again (64: 203 us and 107 us), the float64 values spilling.
FORM_FACTOR_REGISTERS = 128
BIN_SEARCH_REGISTERS = 80

#: Whether this Warp takes a kernel's register cap (``wp.kernel(cuda_max_registers=...)``).
TAKES_REGISTER_CAPS = "cuda_max_registers" in inspect.signature(wp.kernel).parameters


def capped_kernel(registers: int):
    """``wp.kernel`` with at most ``registers`` registers a thread in its CUDA code, where this
    Warp takes the cap (``cuda_max_registers``); plain ``wp.kernel`` otherwise (older Warp,
    where the kernel then runs uncapped). The CPU code is the same either way."""
    return wp.kernel(cuda_max_registers=registers) if TAKES_REGISTER_CAPS else wp.kernel
