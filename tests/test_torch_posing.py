"""Torch's device posing (``backends/torch/scene_pose.py``): every posed table of every frame is,
byte for byte, the host upload's of the posed geometry, on every Torch device, posed anew and
(on CUDA) replayed from the posing's graphs; frames posed on the device equal those posed on
the host; a pose table that does not fit is refused.
"""

from __future__ import annotations

import functools

import numpy as np
import pytest

torch = pytest.importorskip("torch", reason="torch not installed")

from backends.torch import TorchBackend
from framework.core.geometry import SceneGeometry
from framework.dynamic.animation import Animation
from framework.dynamic.frames import device_posing
from tests.test_device_posing import CONFIG, _dynamic, _every_track, assert_frames_posed_alike

DEVICES = [d.name for d in TorchBackend.devices()]


def _tables(scene) -> dict[str, bytes]:
    """The bytes of every posed table of a TorchScene, by name (``Layout.posed``)."""
    views = scene.layout.posed.views(scene.posed)
    return {name: view.cpu().numpy().tobytes() for name, view in views.items()}


def _differing(backend: TorchBackend, animation: Animation, times) -> list[tuple[float, str]]:
    """(t, table) of every posed table that device posing makes otherwise than the host upload
    of ``animation.frame(t)``. Each frame's scenes are freed before the next, so the posed
    buffers come round again and, on CUDA, the posing replays its graph of each buffer."""
    rest = SceneGeometry.build(animation.scene, CONFIG)
    at_rest = _tables(backend.upload(rest))["faces.origin"]
    wrong, moved = [], 0
    for t in times:
        host = _tables(backend.upload(SceneGeometry.build(animation.frame(t), CONFIG)))
        posed_scene = backend.upload_posed(rest, animation.poses(t))
        device = _tables(posed_scene)
        del posed_scene
        wrong += [(float(t), name) for name in host if host[name] != device[name]]
        moved += host["faces.origin"] != at_rest
    assert moved >= len(times) - 1  # the frames move (t = 0 may be the rest pose)
    return wrong


@pytest.mark.parametrize("device", DEVICES)
def test_torch_poses_every_frame_as_the_host_does(device):
    """36 frames of scenarios/dynamic.yaml and 24 of the every-track animation (a spin about a
    tilted axis, keyframes, a to-and-fro slide, an orbiting light)."""
    backend = TorchBackend(device)
    assert device_posing(backend)
    dynamic = _dynamic().animation
    assert _differing(backend, dynamic, dynamic.times(36)) == []
    animation = _every_track()
    assert _differing(backend, animation, np.linspace(0.0, 2.3, 24)) == []
    if backend.is_cuda:  # the frames came round the pooled buffers and replayed their graphs
        assert backend.posing.graphs.uses.replayed > 0


@pytest.mark.parametrize("device", DEVICES)
def test_torch_frames_posed_on_the_device_equal_those_posed_on_the_host(device):
    assert_frames_posed_alike(functools.partial(TorchBackend, device))


def test_torch_refuses_a_pose_table_of_another_scene():
    animation = _every_track()
    rest = SceneGeometry.build(animation.scene, CONFIG)
    table = animation.poses(0.3)
    wrong = type(table)(table.rotation, table.pivot, table.translation, table.face_group[:-1],
                        table.light_group)
    with pytest.raises(ValueError, match="pose table for 15 faces and 1 lights; the rest scene "
                                         "has 16 and 1"):
        TorchBackend("cpu").upload_posed(rest, wrong)
