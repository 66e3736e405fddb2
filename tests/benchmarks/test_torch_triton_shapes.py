"""pytest-benchmark: the program shapes (items per program, warps) of Torch's Triton kernels on a
card. CUDA only.

Skipped by the default ``pytest`` run (``--benchmark-skip`` in pyproject) and without a usable
CUDA device. Run the sweep with

    pytest tests/benchmarks/test_torch_triton_shapes.py --benchmark-only -s

For each shape of ``SHAPES`` every kernel of ``KERNELS`` is given that shape
(``backends.torch.kernels.SHAPES``) and ``linkbench profile torch --case fast`` runs (the box at
256 bins, A_min 1/1024, AR: link creation, direct light, one bounce, render), on a backend of its
own, so that its CUDA graphs are captured with that shape. Printed with ``-s``: each kernel's
summed device time per shape and the link-creation and bounce wall times; ``extra_info`` holds
them. A kernel's results do not depend on its shape; the conformance tests check that on the
shape the backend ships.
"""

from __future__ import annotations

import pytest

torch = pytest.importorskip("torch")

from backends.torch import TorchBackend, kernels  # noqa: E402
from framework.harness.measure.kernel_profile import profile  # noqa: E402
from tests.devices import usable, why_none  # noqa: E402

#: The kernels whose shape the sweep changes, with the phase whose profile times them.
KERNELS = {"bin_search_recode_kernel": "lc", "oracle_kernel": "lc", "refine_kernel": "lc",
           "local_kernel": "bounce", "gather_ar_kernel": "bounce", "push_ar_kernel": "bounce",
           "pull_kernel": "bounce"}
SHAPES = [(256, 4), (128, 4), (128, 2), (64, 2), (64, 1), (256, 8), (512, 8), (32, 1)]
CUDA = usable(TorchBackend, "gpu") if kernels.triton is not None else []
pytestmark = pytest.mark.skipif(not CUDA, reason="" if CUDA else
                                why_none(TorchBackend, "gpu") or "Triton is not installed")


def _kernel_ms(record: dict) -> dict[str, float]:
    """Each swept kernel's summed device ms in a profile (absent: not among the top ones)."""
    times = {}
    for name, phase in KERNELS.items():
        for row in record["phases"][phase]["top"]:
            if row["name"] == name:
                times[name] = row["ms"]
    return times


def test_shape_sweep(benchmark, monkeypatch):
    device = CUDA[0]
    table = {}

    def sweep() -> None:
        for block, warps in SHAPES:
            monkeypatch.setattr(kernels, "SHAPES", {name: (block, warps) for name in KERNELS})
            record = profile("torch", device, "fast", reps=20)
            table[(block, warps)] = {**_kernel_ms(record),
                                     "lc_wall": record["phases"]["lc"]["wall_ms"],
                                     "bounce_wall": record["phases"]["bounce"]["wall_ms"]}

    benchmark.pedantic(sweep, rounds=1, iterations=1)
    columns = [*KERNELS, "lc_wall", "bounce_wall"]
    print(f"\nms per shape (items x warps) on {device}:")
    print("shape     " + " ".join(f"{c[:14]:>14}" for c in columns))
    for (block, warps), row in table.items():
        cells = " ".join(f"{row.get(c, float('nan')):14.4f}" for c in columns)
        print(f"{block:>4} x {warps:<3} {cells}")
    benchmark.extra_info["ms"] = {f"{b}x{w}": row for (b, w), row in table.items()}
