"""Triton kernels of the Torch backend's costliest elementwise work on CUDA, named for the
module they serve: the oracle and a planned round's writes (``refine.py``), bin search with
recode, form factor included (``recode.py``), each one kernel where the eager tensor code is
60, 30 and about 220 kernels (bin search about 90 of them); a planned link creation's marks,
topology and push-down (``tree.py``) and IV reduction (``reduce.py``), a few kernels each where
the eager code is about 25; the bounce's steps (``light.py``), direct light (``direct.py``:
one launch where the eager code is about 70), a render of up to
``render.TILED_TARGETS`` targets (``render.py``: one launch where the eager code is about 265)
and device posing (``pose.py``: two launches where the tensor code is about 120, in float64).
Triton ships with PyTorch's CUDA builds. The kernels are on by default on CUDA
(``LINKBENCH_TORCH_TRITON=0`` turns them off); where they are off or Triton is missing, the
backend runs the eager code, and its device description says which (``linkbench backends``).

The kernels compute exactly the eager code's float32 operations in its order: they are built
without floating-point contraction (no fused multiply-add), with IEEE division and square
root, so the oracle's decisions equal the eager ones bit for bit. Bin search's offsets and
the form factor's edge terms are float64, as in the eager code.

The kernels are plain functions until first use: ``compiled(fn)`` gives Triton's JIT of it for
CUDA tensors and ``interpreted(fn)`` Triton's interpreter, which runs it on CPU tensors (the
tests check the kernels against the eager code that way, without a GPU).
"""

from __future__ import annotations

import functools

import torch

from framework.toolkit import Switch

VARIABLE = "LINKBENCH_TORCH_TRITON"
# On: compiled and gated on an H100 (2026-12-15, Triton 3.6.0, torch 2.11: the CUDA tests pass
# with and without them), where they cut a planned AR link creation at 256 bins, A_min 1/1024
# from 8.77 to 2.24 ms (reports/gpu/h100-2026-12-15).
DEFAULT = "1"
TRITON = Switch(VARIABLE, ("0", "1"), {"*": DEFAULT})
#: Items per program of a kernel without an entry in SHAPES, and its warps: one item a thread.
#: On an H200 two items a thread (256 on 4 warps) cost the recode 0.395 ms against 0.239 and a
#: link creation at 256 bins, A_min 1/1024 0.88 ms against 0.70
#: (reports/gpu/h200-2026-12-24-torch-shapes).
BLOCK = 128
WARPS = 4
#: (items per program, warps) of the kernels that another shape serves better, by name; the
#: sweep ``tests/benchmarks/test_torch_triton_shapes.py`` measures them on a card.
SHAPES: dict[str, tuple[int, int]] = {}

try:
    import triton
except ImportError:   # a CPU build of torch comes without it
    triton = None


def wanted() -> bool:
    """Whether ``LINKBENCH_TORCH_TRITON`` turns the kernels on (1) or off (0); unset: DEFAULT.

    Raises:
        ConfigError: the variable is set to anything else.
    """
    return TRITON.value() == "1"


def enabled(device: torch.device) -> bool:
    """Whether stages on ``device`` run the Triton kernels: CUDA, Triton installed, wanted."""
    return device.type == "cuda" and triton is not None and wanted()


def status(device: torch.device) -> str:
    """A few words for the device description: which kernels the stages run."""
    if device.type != "cuda":
        return "eager tensor ops"
    if triton is None:
        return "eager tensor ops (Triton not installed)"
    if not wanted():
        return f"eager tensor ops (Triton kernels off by {VARIABLE}=0)"
    return f"Triton {triton.__version__} kernels"


@functools.cache
def compiled(fn, sizes: tuple[int, ...] = ()):
    """Triton's JIT of the kernel function ``fn`` (CUDA tensors), not specialised on the
    integer arguments at the positions ``sizes``: Triton otherwise compiles a variant per
    value class (1, a multiple of 16, other) of each, so the first frame of a moving scene
    whose count fell in a new class compiled it mid-run (a 177 ms Torch frame on an H100)."""
    return triton.jit(fn, do_not_specialize=sizes)


@functools.cache
def interpreted(fn):
    """Triton's interpreter of the kernel function ``fn`` (CPU tensors; for tests)."""
    from triton.runtime.interpreter import InterpretedFunction
    return InterpretedFunction(fn)


def shape(fn) -> tuple[int, int]:
    """(items per program, warps) of kernel ``fn``: its ``SHAPES`` entry, else (BLOCK, WARPS)."""
    return SHAPES.get(fn.__name__, (BLOCK, WARPS))


def launch(fn, count: int, *args, **constants) -> None:
    """Runs kernel ``fn`` over ``count`` items in programs of its ``shape``, on the device of
    its first tensor argument: compiled on CUDA (without contraction), interpreted on the CPU.
    A kernel's results do not depend on its shape (each item is computed alone)."""
    if count <= 0:
        return
    device = next(a.device for a in args if isinstance(a, torch.Tensor))
    block, warps = shape(fn)
    grid = (triton.cdiv(count, block),)
    if device.type == "cuda":
        sizes = tuple(k for k, a in enumerate(args) if isinstance(a, int) and not isinstance(a, bool))
        compiled(fn, sizes)[grid](*args, BLOCK=block, num_warps=warps, enable_fp_fusion=False,
                                  **constants)
    else:
        interpreted(fn)[grid](*args, BLOCK=block, **constants)
