"""Frames posed on an OpenCL device (``backends.opencl.scene_pose``, ``kernels/pose.cl``): the
posed face, float64 face, material and light tables equal, byte for byte, those of the host's
posed geometry on every frame of the dynamic scene and of an animation with every kind of
track; frames posed on the device equal those posed on the host; device posing is declared
only with cl_khr_fp64, and the pose program is built without contraction.

Skipped where pyopencl is not installed or no OpenCL device is present.
"""

from __future__ import annotations

import dataclasses
from importlib import resources

import numpy as np
import pytest

cl = pytest.importorskip("pyopencl", reason="pyopencl not installed")

from backends.opencl import OpenCLBackend, device_runtime
from backends.opencl.kernels.programs import EXACT_PROGRAMS, exact_options
from framework.core.geometry import SceneGeometry
from framework.dynamic.animation import Animation
from framework.dynamic.frames import device_posing, frame_camera, run_frames
from tests.devices import needs_usable, usable
from tests.test_device_posing import CONFIG, _dynamic, _every_track

DEVICES = usable(OpenCLBackend)
needs_device = needs_usable(OpenCLBackend)
TABLES = ("faces", "faces64", "materials", "lights")


def _posing_backend(device: str, **options) -> OpenCLBackend:
    """An OpenCLBackend on ``device``; the test is skipped where it declares no device posing
    (no cl_khr_fp64)."""
    backend = OpenCLBackend(device, **options)
    if not backend.capabilities.device_posing:
        pytest.skip(f"{device} has no cl_khr_fp64: no device posing")
    return backend


def _tables(backend: OpenCLBackend, scene) -> dict[str, bytes]:
    """The bytes of a DeviceScene's face, face64, material and light tables, read back with
    ``Runtime.to_host``."""
    return {name: backend.runtime.to_host(getattr(scene, name)).tobytes() for name in TABLES}


def _differing(backend: OpenCLBackend, animation: Animation, times) -> list[tuple[float, str]]:
    """(t, table) of every table that device posing makes otherwise than the host upload of
    ``animation.frame(t)``. The host scene stays alive while the frame is posed, so the posed
    tables cannot be its pooled buffers over again; the rest scene is uploaded once for all
    the frames."""
    rest = SceneGeometry.build(animation.scene, CONFIG)
    at_rest = _tables(backend, backend.upload(rest))["faces"]
    wrong, moved, kept = [], 0, None
    for t in times:
        host_scene = backend.upload(SceneGeometry.build(animation.frame(t), CONFIG))
        host = _tables(backend, host_scene)
        posed_scene = backend.upload_posed(rest, animation.poses(t))
        assert posed_scene.faces.buffer.int_ptr != host_scene.faces.buffer.int_ptr
        assert posed_scene.tree_offset is host_scene.tree_offset  # the layout is shared
        kept = kept or backend._rests.value
        assert backend._rests.value is kept
        device = _tables(backend, posed_scene)
        wrong += [(float(t), name) for name in TABLES if host[name] != device[name]]
        moved += host["faces"] != at_rest
    assert moved >= len(times) - 1  # the frames move (t = 0 may be the rest pose)
    return wrong


@needs_device
@pytest.mark.parametrize("bin_search_double", [None, False])
@pytest.mark.parametrize("device", DEVICES)
def test_opencl_poses_every_frame_as_the_host_does(device, bin_search_double):
    """36 frames of scenarios/dynamic.yaml and 24 of the every-track animation; with the
    float64 face table (None: where the device has fp64) and without it (its placeholder)."""
    backend = _posing_backend(device, bin_search_double=bin_search_double)
    dynamic = _dynamic().animation
    assert _differing(backend, dynamic, dynamic.times(36)) == []
    animation = _every_track()
    assert _differing(backend, animation, np.linspace(0.0, 2.3, 24)) == []


@needs_device
@pytest.mark.parametrize("device", DEVICES)
def test_frames_posed_on_the_device_equal_those_posed_on_the_host(device):
    scenario = _dynamic()
    camera = frame_camera(scenario)
    backend = _posing_backend(device)
    host = run_frames(OpenCLBackend(device), scenario, 4, camera, "fast", posing="host")
    posed = run_frames(backend, scenario, 4, camera, "fast", posing="device")
    assert len(host) == len(posed) == 4
    for a, b in zip(host, posed):
        assert a.counts == b.counts
        np.testing.assert_array_equal(a.pixels, b.pixels)


@needs_device
def test_device_posing_needs_fp64(monkeypatch):
    """A device without cl_khr_fp64 declares no device posing, and its upload_posed raises."""
    real = device_runtime.DeviceFeatures.of
    monkeypatch.setattr(device_runtime.DeviceFeatures, "of",
                        lambda device: dataclasses.replace(real(device), fp64=False))
    backend = OpenCLBackend(DEVICES[0])
    assert not backend.capabilities.device_posing and not device_posing(backend, "auto")
    assert OpenCLBackend.capabilities.device_posing  # narrowed on the instance only
    animation = _dynamic().animation
    with pytest.raises(NotImplementedError, match="no device posing"):
        backend.upload_posed(SceneGeometry.build(animation.scene, CONFIG), animation.poses(0.0))


def test_the_pose_program_is_built_without_contraction():
    source = resources.files("backends.opencl.kernels").joinpath("pose.cl").read_text()
    assert "#pragma OPENCL FP_CONTRACT OFF" in source
    options = ("-cl-std=CL1.2", "-cl-mad-enable", "-cl-fast-relaxed-math", "-DX")
    assert "pose" in EXACT_PROGRAMS
    assert exact_options("pose", options) == ("-cl-std=CL1.2", "-DX")
    assert exact_options("links", options) == options
