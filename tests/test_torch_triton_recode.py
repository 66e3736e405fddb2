"""The Torch backend's bin search and recode kernel (``kernels.recode.bin_search_recode_kernel``)
against the eager ``recode.bin_search`` and ``recode.recode_links``, run by Triton's
interpreter on CPU tensors in a child process (``TRITON_INTERPRET=1`` before Triton is
imported), on the box and random scenes, AR and IV, k = 2, 4 and 8:

- src, dst, kind, the sender's compact index, dist and dist2 equal bit for bit;
- weights within WEIGHT_ATOL_F * pi / C_fb_r + WEIGHT_RTOL * |w|: the form factor within
  WEIGHT_ATOL_F (the separate form-factor kernel's bound before it joined this one) times the
  weight's pi / C_fb_r, and the roundings of the product and the quotient;
- with a device-side count, the links below it the same values bit for bit, and the slots past
  it (which hold other real links) not read: they hold the record of no link;
- reading its links through an index list (IV's kept links), the records of the gathered
  links bit for bit.

On CUDA the conformance tests run the compiled kernel. Skipped where Triton is absent.
"""

from __future__ import annotations

import pytest

pytest.importorskip("torch")
pytest.importorskip("triton", reason="Triton not installed")

WEIGHT_ATOL_F = 2e-7
WEIGHT_RTOL = 2.0 ** -22   # two float32 roundings
CASES = (("box", 64, 1 / 64, "ar"), ("box", 64, 1 / 64, "iv"), ("box", 256, 1 / 4, "ar"),
         (11, 64, 1 / 64, "ar"), (3, 256, 1 / 16, "ar"), (5, 16, 1 / 16, "iv"))
EXACT = ("src", "dst", "kind", "sender", "dist", "dist2")


def _compare(got, want, bins, scene) -> float:
    """Asserts ``got`` (kernel) matches ``want`` (eager Recoded); returns the largest weight
    error in units of its tolerance."""
    import math

    import torch

    for name in EXACT:
        assert torch.equal(getattr(got, name), getattr(want, name)), f"{name} differs"
    cosine = scene.cosine_weight[bins.receiver_bin]
    tolerance = WEIGHT_ATOL_F * math.pi / cosine + WEIGHT_RTOL * want.weight.abs()
    error = (got.weight - want.weight).abs() / tolerance
    assert bool((error <= 1.0).all()), f"weights off by {float(error.max())} tolerances"
    return float(error.max()) if error.numel() else 0.0


def _check_padded(scene, tree, links, unpadded) -> None:
    """The kernel with a device-side count of half the links: the first half as without it,
    the other half (the same links reversed: real nodes) unread, the record of no link."""
    import torch

    from backends.torch import recode
    from backends.torch.scene import Links
    from framework.core.outputs import RADIANCE

    half = links.sender.shape[0] // 2
    padded = Links.of(torch.cat([links.sender[:half], links.receiver[half:]]),
                      torch.cat([links.receiver[:half], links.sender[half:]]))
    got = recode.recode_links(scene, tree, padded, recode.DeferredBins(torch.tensor(half)))
    record = {"src": 0, "dst": 0, "sender": 0, "kind": RADIANCE, "weight": 0.0,
              "dist": float("inf"), "dist2": float("inf")}
    for name, value in record.items():
        column = getattr(got, name)
        assert torch.equal(column[:half], getattr(unpadded, name)[:half]), f"{name} differs"
        assert bool((column[half:] == value).all()), f"padded {name} is not {value}"


def _check_indexed(scene, tree, links) -> None:
    """The kernel reading its links through an index list (IV's kept links), every other link
    in reverse order with a device-side count of a third of them: the same records, bit for
    bit, as the kernel on the gathered links; the slots past the count the record of no
    link."""
    import torch

    from backends.torch import recode
    from backends.torch.scene import Links

    index = torch.arange(links.sender.shape[0] - 1, -1, -2)
    count = torch.tensor(index.shape[0] // 3)
    got = recode._recoded_by_kernel(scene, tree, links, count, index)
    chosen = Links.of(links.sender[index], links.receiver[index])
    want = recode.recode_links(scene, tree, chosen, recode.DeferredBins(count))
    for name in want.COLUMNS:
        assert torch.equal(getattr(got, name), getattr(want, name)), f"indexed {name} differs"


def _check_case(case) -> str:
    from backends.torch import recode
    from tests.test_torch_triton import _case

    _, scene, creation = _case(*case)
    links, tree = creation.links, creation.tree
    bins = recode.bin_search(scene, links)   # eager: kernels are off on the CPU
    want = recode.recode_links(scene, tree, links, bins)
    got = recode.recode_links(scene, tree, links, recode.DeferredBins())
    error = _compare(got, want, bins, scene)
    _check_padded(scene, tree, links, got)
    _check_indexed(scene, tree, links)
    return f"{len(links)} links equal, weights within {error:.2f} of their tolerance"


def _check() -> None:
    """Runs in the child process (interpreter on)."""
    for case in CASES:
        print(case, _check_case(case))


@pytest.mark.slow
def test_bin_search_recode_kernel_equals_the_eager_code_in_the_interpreter():
    from tests.test_torch_triton import interpreted

    assert interpreted("tests.test_torch_triton_recode").count("equal") == len(CASES)


def test_bin_search_defers_to_the_kernel_only_where_the_kernels_are_on(monkeypatch):
    import torch

    from backends.torch import kernels, recode
    from tests.test_torch_triton import _case

    _, scene, creation = _case(5, 16, 1 / 16, "iv")
    assert isinstance(recode.bin_search(scene, creation.links), recode.Bins)
    monkeypatch.setattr(kernels, "enabled", lambda device: True)
    count = torch.tensor(3)
    deferred = recode.bin_search(scene, creation.links, count)
    assert isinstance(deferred, recode.DeferredBins) and deferred.count is count
