"""The Torch backend's render kernel (``kernels.render.radiance_kernel``) against its eager
render, run by Triton's interpreter on CPU tensors in a child process (``TRITON_INTERPRET=1``
before Triton is imported): on the box and a random scene, flat and smoothed, in the dense and
the sparse light storage (whose Lout is an expanded view), with the lights in the image.

The hits, the descent and the lookups are the eager float32 operations in their order, but
torch's own cross product is not (on the CPU it rounds as a fused multiply-add would: a hit's a
or b an ulp apart, which moves a smoothed value by as much), and the front bin's angle is the
eager code's float32 atan2 against the kernel's float64 one rounded once. So at most MISMATCH
of the pixels may differ by more than RTOL of the brightest value (as
``tests/test_light_conformance.py`` compares renders with the reference); the printout says
how many are equal bit for bit. On CUDA the conformance tests run the compiled kernel. Skipped
where Triton is absent.
"""

from __future__ import annotations

import pytest

pytest.importorskip("torch")
pytest.importorskip("triton", reason="Triton not installed")

MISMATCH = 0.002
RTOL = 1e-5
CASES = (("box", False, "dense"), ("box", True, "dense"), ("box", True, "sparse"),
         (7, True, "dense"), (7, False, "sparse"))


def _check_case(source, smooth: bool, storage: str) -> str:
    import dataclasses

    import torch

    from backends.torch import TorchBackend, render
    from framework.core.config import LinkConfig
    from framework.core.geometry import SceneGeometry
    from framework.core.randomscene import random_scene
    from framework.core.stages import RenderOptions
    from framework.flow.pipeline import create_links, untimed
    from framework.flow.transport import transport
    from tests.conftest import cornell_box

    backend = TorchBackend("cpu")
    scene = cornell_box() if source == "box" else random_scene(source, 12)
    camera = dataclasses.replace(cornell_box().camera, width=40, height=30)
    config = LinkConfig(64, 1 / 16, "ar", storage=storage)
    creation = create_links(backend, SceneGeometry.build(scene, config), untimed(backend))
    light = transport(backend, creation.scene, creation.tree, creation.recoded, 2,
                      untimed(backend)).light
    options = RenderOptions(smooth=smooth)
    start, direction = render.device_rays(camera, creation.scene.device)
    want = render._radiance(creation.scene, creation.tree, light, camera, options)
    got = render.radiance_by_kernel(creation.scene, creation.tree, light, start, direction,
                                    options)
    scale = float(want.max())
    differ = ((got - want).abs() > RTOL * scale).any(dim=1)
    assert float(differ.float().mean()) <= MISMATCH, f"{int(differ.sum())} pixels differ"
    lit = creation.scene.geometry.lights.count and bool((want > 0).any())
    assert lit and bool(torch.isfinite(got).all())
    same = int((got == want).all(dim=1).sum())
    return (f"{source} smooth={smooth} {storage}: {len(differ) - int(differ.sum())} of "
            f"{len(differ)} equal within {RTOL:g} of the brightest, {same} bit for bit")


def _check() -> None:
    """Runs in the child process (interpreter on)."""
    for case in CASES:
        print(_check_case(*case))


@pytest.mark.slow
def test_render_kernel_equals_the_eager_render_in_the_interpreter():
    from tests.test_torch_triton import interpreted

    out = interpreted("tests.test_torch_triton_render")
    assert out.count(" equal") == len(CASES), out


def test_the_render_takes_the_kernel_only_where_the_kernels_are_on(monkeypatch):
    import dataclasses

    from backends.torch import kernels, render
    from framework.core.stages import RenderOptions
    from tests.conftest import cornell_box
    from tests.test_torch_triton import _case

    called = []
    monkeypatch.setattr(render, "radiance_by_kernel", lambda *args: called.append(args))
    monkeypatch.setattr(render, "tiled", lambda scene: False)
    backend, scene, creation = _case("box", 16, 1 / 16, "ar")
    light = backend.init_light(scene, creation.tree, backend.direct_light(scene, creation.tree))
    camera = dataclasses.replace(cornell_box().camera, width=4, height=3)
    render._radiance(scene, creation.tree, light, camera, RenderOptions())
    assert not called
    monkeypatch.setattr(kernels, "enabled", lambda device: True)
    render._radiance(scene, creation.tree, light, camera, RenderOptions())
    assert len(called) == 1


INT_POINTERS = ("offset_ptr", "child0_ptr", "level_ptr", "compact_ptr")
INTS = ("n", "m", "num_faces", "k", "depth", "s_patch", "s_bin", "s_channel", "num_lights")


def compile_sm90(fn, types: dict[str, str], constexprs: dict) -> str:
    """The PTX of kernel function ``fn`` compiled by Triton for an sm_90 card (an H100) on this
    machine, its parameters typed by ``types`` (name: Triton type, ``*fp32`` where absent) and
    ``constexprs``; skips where this Triton cannot compile for CUDA (no ptxas)."""
    import inspect

    import triton
    from triton.backends.compiler import GPUTarget
    from triton.compiler import ASTSource

    names = inspect.signature(fn).parameters
    signature = {name: "constexpr" if name in constexprs else types.get(name, "*fp32")
                 for name in names}
    source = ASTSource(triton.jit(fn), signature, constexprs=constexprs)
    try:
        binary = triton.compile(source, target=GPUTarget("cuda", 90, 32),
                                options={"enable_fp_fusion": False})
    except OSError as error:   # its ptxas missing or not runnable on this machine
        pytest.skip(f"Triton cannot compile for CUDA here: {error}")
    except RuntimeError as error:   # a Triton that says it has no ptxas
        if "ptxas" not in str(error) or "not found" not in str(error).lower():
            raise
        pytest.skip(f"Triton cannot compile for CUDA here: {error}")
    return binary.asm["ptx"]


@pytest.mark.parametrize("smooth", [False, True], ids=["flat", "smooth"])
def test_render_kernel_compiles_for_an_h100_without_one(smooth):
    """Triton compiles the kernel to an sm_90 binary here (its ptxas ships with it), without
    fused multiply-adds and with IEEE float32 divisions: what the CUDA device will run."""
    from backends.torch.kernels import render

    types = {**{name: "i32" for name in INTS}, **{name: "*i64" for name in INT_POINTERS}}
    ptx = compile_sm90(render.radiance_kernel, types, {"SMOOTH": smooth, "BLOCK": 128})
    assert "fma.rn.f32" not in ptx and ptx.count("div.rn.f32") >= 3
