"""The Warp backend's per-frame buffers: upload slots refilled in place for a moved scene (never
a live scene's)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

wp = pytest.importorskip("warp")

from backends.warp import WarpBackend
from backends.warp.upload import UploadPool, upload
from framework.core.config import LinkConfig
from framework.core.geometry import SceneGeometry
from framework.harness.animation_file import load_animated_scenario
from tests.conftest import ROOT

DEVICES = [d.name for d in WarpBackend.devices()]
CONFIG = LinkConfig(16, 1 / 64, "ar")


def _scenario(frames: int, bounces: int = 2):
    loaded = load_animated_scenario(ROOT / "scenarios" / "dynamic.yaml", frames=frames)
    return dataclasses.replace(loaded, bounces=bounces, config=CONFIG,
                               render=dataclasses.replace(loaded.render, width=8, height=8))


def _posed(t: float) -> SceneGeometry:
    scenario = _scenario(4)
    return SceneGeometry.build(scenario.animation.frame(t), scenario.config)


def _assert_uploaded(scene, geometry: SceneGeometry) -> None:
    """Every array of ``scene`` holds ``geometry``'s values, as the kernels read them."""
    faces, records = geometry.faces, scene.data.faces.numpy()
    for name in ("origin", "u", "v", "normal", "tangent", "bitangent"):
        np.testing.assert_array_equal(records[name], getattr(faces, name).astype(np.float32))
        np.testing.assert_array_equal(records[name + "64"], getattr(faces, name))
    for name in ("area", "box_min", "box_max"):
        np.testing.assert_array_equal(records[name], getattr(faces, name).astype(np.float32))
    np.testing.assert_array_equal(records["levels"], geometry.tree.levels)
    np.testing.assert_array_equal(scene.data.offset.numpy(), geometry.tree.offset)
    np.testing.assert_array_equal(scene.data.cosine_weight.numpy(),
                                  geometry.bins.cosine_weight.astype(np.float32))
    np.testing.assert_array_equal(scene.albedo.numpy(), faces.albedo.astype(np.float32))
    np.testing.assert_array_equal(scene.emission.numpy(), faces.emission.astype(np.float32))
    lights = scene.lights.numpy()
    for name in ("origin", "u", "v", "normal", "area"):
        np.testing.assert_array_equal(lights[name], getattr(geometry.lights, name))
    np.testing.assert_array_equal(lights["radiance"],
                                  geometry.lights.radiance.astype(np.float32))
    assert scene.data.num_faces == faces.count and scene.data.half == geometry.config.front_bins


def _pointers(scene) -> tuple:
    return (scene.data.faces.ptr, scene.data.offset.ptr, scene.data.cosine_weight.ptr,
            scene.albedo.ptr, scene.emission.ptr, scene.lights.ptr)


@pytest.mark.parametrize("device", DEVICES)
def test_a_moved_scene_refills_its_layout_s_slot_and_a_live_one_keeps_its_own(device):
    pool = UploadPool()
    rest, moved, later = _posed(0.0), _posed(1.0), _posed(2.0)
    assert not np.array_equal(rest.faces.origin, moved.faces.origin)
    first = upload(rest, device, pool)
    pointers = _pointers(first)
    live = upload(moved, device, pool)              # the first scene is live: a new slot
    assert not set(pointers) & set(_pointers(live))
    _assert_uploaded(first, rest)
    _assert_uploaded(live, moved)
    del first
    again = upload(later, device, pool)             # the freed scene's slot, refilled
    assert _pointers(again) == pointers
    _assert_uploaded(again, later)
    _assert_uploaded(live, moved)


def test_a_slot_serves_one_layout():
    pool = UploadPool()
    coarse = _posed(0.0)
    fine = SceneGeometry.build(coarse.scene, LinkConfig(64, 1 / 256, "iv"))
    freed = upload(coarse, "cpu", pool)
    pointers = _pointers(freed)
    del freed
    other = upload(fine, "cpu", pool)              # another TREE layout and bin table
    assert not set(pointers) & set(_pointers(other))
    _assert_uploaded(other, fine)
