"""The Torch backend's direct light kernel (``kernels.direct.direct_kernel``) against its eager
direct light, run by Triton's interpreter on CPU tensors in a child process
(``TRITON_INTERPRET=1`` before Triton is imported): on the box and random scenes whose faces
shadow each other, every leaf's E_direct within RTOL of the largest (the eager code sums the
samples and projects the shadow segments by matrix products, in the library's order); the
kernel compiled for an sm_90 card here. Skipped where Triton is absent.
"""

from __future__ import annotations

import pytest

pytest.importorskip("torch")
pytest.importorskip("triton", reason="Triton not installed")

RTOL = 1e-5
CASES = ("box", 3, 11)


def _check_case(source) -> str:
    import torch

    from backends.torch import TorchBackend, light_direct
    from framework.core.config import LinkConfig
    from framework.core.geometry import SceneGeometry
    from framework.core.randomscene import random_scene
    from framework.flow.pipeline import create_links, untimed
    from tests.conftest import cornell_box

    backend = TorchBackend("cpu")
    scene = cornell_box() if source == "box" else random_scene(source, 16)
    creation = create_links(backend, SceneGeometry.build(scene, LinkConfig(16, 1 / 64, "ar")),
                            untimed(backend))
    uploaded, tree = creation.scene, creation.tree
    leaves = torch.nonzero(tree.first_child < 0).flatten()
    want = light_direct._fill(uploaded, tree.key, leaves, torch.empty(len(tree.key), 3))
    got = light_direct.direct_by_kernel(uploaded, tree.key, leaves,
                                        torch.zeros(len(tree.key), 3))
    scale = float(want.max())
    assert scale > 0, "no direct light to compare"
    error = float((got - want).abs().max()) / scale
    assert error <= RTOL, f"E_direct off by {error:.2e} of the largest"
    shadowed = int((want[leaves] == 0).all(dim=1).sum())
    return f"{source}: {len(leaves)} leaves equal within {error:.1e}, {shadowed} in shadow"


def _check() -> None:
    """Runs in the child process (interpreter on)."""
    for case in CASES:
        print(_check_case(case))


@pytest.mark.slow
def test_direct_kernel_equals_the_eager_direct_light_in_the_interpreter():
    from tests.test_torch_triton import interpreted

    out = interpreted("tests.test_torch_triton_direct")
    assert out.count(" equal") == len(CASES), out


def test_direct_kernel_compiles_for_an_h100_without_one():
    from backends.torch.kernels import direct
    from tests.test_torch_triton_render import compile_sm90

    types = {"count": "i32", "s": "i32", "f": "i32", "leaves_ptr": "*i64", "key_ptr": "*i64",
             "node_face_ptr": "*i64", "centre64_ptr": "*fp64", "normal64_ptr": "*fp64",
             "point64_ptr": "*fp64", "planes_ptr": "*fp64", "offsets_ptr": "*fp64"}
    ptx = compile_sm90(direct.direct_kernel, types, {"SHADOW": 1e-5, "BLOCK": 128})
    assert "fma.rn.f" not in ptx and "sqrt.rn.f32" in ptx


def test_direct_light_takes_the_kernel_only_where_the_kernels_are_on(monkeypatch):
    import torch

    from backends.torch import kernels, light_direct
    from tests.test_torch_triton import _case

    _, scene, creation = _case("box", 16, 1 / 16, "ar")
    tree, called = creation.tree, []
    monkeypatch.setattr(light_direct, "direct_by_kernel", lambda *args: called.append(args))
    leaves = torch.nonzero(tree.first_child < 0).flatten()
    light_direct._fill(scene, tree.key, leaves, torch.empty(len(tree.key), 3))
    assert not called
    monkeypatch.setattr(kernels, "enabled", lambda device: True)
    light_direct._fill(scene, tree.key, leaves, torch.empty(len(tree.key), 3))
    assert len(called) == 1
