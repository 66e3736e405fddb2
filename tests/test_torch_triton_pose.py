"""The Torch backend's posing kernels (``kernels.pose``) against the host upload, run by Triton's
interpreter on CPU tensors in a child process (``TRITON_INTERPRET=1`` before Triton is
imported): every posed table of every frame of the dynamic box and of an animation with every
kind of track, byte for byte; the kernels compiled for an sm_90 card here, with IEEE float64
division and square root and no fused multiply-add. Skipped where Triton is absent.
"""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("torch")
pytest.importorskip("triton", reason="Triton not installed")


def _differing(animation, times) -> list[tuple[float, str]]:
    """(t, table) of every table that ``scene_pose.pose_by_kernel`` (then ``derive``) writes
    otherwise than the host upload of ``animation.frame(t)`` (the posed buffer zeroed first,
    so that nothing the kernels leave out goes unseen)."""
    from backends.torch import TorchBackend, scene_pose
    from framework.core.geometry import SceneGeometry
    from tests.test_device_posing import CONFIG

    backend = TorchBackend("cpu")
    rest = SceneGeometry.build(animation.scene, CONFIG)
    wrong = []
    for t in times:
        host = backend.upload(SceneGeometry.build(animation.frame(t), CONFIG))
        posed = backend.uploads.take(rest, backend.torch_device)
        posed.posed.zero_()
        table = animation.poses(t)
        moved = scene_pose.RestScene(rest, table, backend.torch_device)
        moved.send(table)
        views = posed.layout.posed.views(posed.posed)
        scene_pose.pose_by_kernel(views, moved)
        scene_pose.derive(posed.layout, views)
        want = host.layout.posed.views(host.posed)
        wrong += [(float(t), name) for name in want
                  if want[name].numpy().tobytes() != views[name].numpy().tobytes()]
    return wrong


def _check() -> None:
    """Runs in the child process (interpreter on)."""
    from tests.test_device_posing import _dynamic, _every_track

    dynamic = _dynamic().animation
    print("dynamic: differing", _differing(dynamic, dynamic.times(12)))
    print("every track: differing", _differing(_every_track(), np.linspace(0.0, 2.3, 8)))


@pytest.mark.slow
def test_pose_kernels_write_the_host_tables_in_the_interpreter():
    from tests.test_torch_triton import interpreted

    out = interpreted("tests.test_torch_triton_pose")
    assert out.count("differing []") == 2, out


@pytest.mark.parametrize("name", ["pose_faces_kernel", "pose_lights_kernel"])
def test_pose_kernels_compile_for_an_h100_without_one(name):
    from backends.torch.kernels import pose
    from tests.test_torch_triton_render import compile_sm90

    fn = getattr(pose, name)
    floats = {"point", "normal", "sample_radiance", "sample_area", "light_radiance",
              "target_origin", "target_u", "target_v", "plane"}
    types = {param: "*fp32" if param in floats or param.startswith("out_") else "*fp64"
             for param in fn.__code__.co_varnames[:fn.__code__.co_argcount]}
    types.update({"group": "*i64", "f": "i32", "n": "i32"})
    constexprs = {"BLOCK": 128, **({"SIDE": 4} if name == "pose_lights_kernel" else {})}
    ptx = compile_sm90(fn, types, constexprs)
    assert "fma.rn.f64" not in ptx and "fma.rn.f32" not in ptx
    assert "div.rn.f64" in ptx and "sqrt.rn.f64" in ptx
