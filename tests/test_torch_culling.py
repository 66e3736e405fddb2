"""The Torch backend's culled tests of large scenes give what the tests of every pair give: the
render's tiled nearest hits (``render_hits``) and direct light's culled shadow test
(``light_direct.culled_blocked``), on the furnished room (975 faces) of ``dynamic_room``."""

from __future__ import annotations

import functools

import pytest

torch = pytest.importorskip("torch")

from backends.torch import light_direct, render, render_hits  # noqa: E402
from backends.torch.scene_upload import upload  # noqa: E402
from framework.dynamic.frames import frame_camera, pose  # noqa: E402
from framework.harness.sweep.animation_file import load_animated_scenario  # noqa: E402
from tests.conftest import ROOT  # noqa: E402

CPU = torch.device("cpu")


@functools.cache
def _room():
    scenario = load_animated_scenario(ROOT / "scenarios" / "dynamic_room.yaml", frames=3)
    return scenario, upload(pose(scenario, 1.0), CPU)


def test_the_room_takes_the_culled_paths():
    _, scene = _room()
    assert render.tiled(scene) and light_direct.culled(scene)


def test_tiled_nearest_hits_are_the_hits_of_every_pair():
    scenario, scene = _room()
    camera = frame_camera(scenario)
    start, direction = render.device_rays(camera, CPU)
    lights = scene.lights
    targets = (lights.target_origin, lights.target_u, lights.target_v)
    tiled = render_hits.tiled_nearest_hits(
        start, direction, render_hits.tile_pixels(camera.height, camera.width, CPU), *targets)
    rays = torch.randperm(direction.shape[0], generator=torch.Generator().manual_seed(3))[:3000]
    dense = render.nearest_hits(start, direction[rays], *targets)
    assert (dense[0] >= 0).float().mean() > 0.5          # mostly hits: the test can fail
    assert torch.equal(tiled[0][rays], dense[0])
    hit = dense[0] >= 0
    for got, want in zip(tiled[1:], dense[1:]):
        assert torch.equal(got[rays][hit], want[hit])


def test_culled_shadow_test_is_the_test_of_every_face():
    _, scene = _room()
    lights = scene.lights
    planes = (lights.face_planes.T, lights.face_offsets)
    key = torch.randperm(scene.nodes.face.shape[0], generator=torch.Generator().manual_seed(5))
    key = key[:200]
    start = (scene.nodes.centre64[key]
             + light_direct.SHADOW_OFFSET * scene.faces.normal64[scene.nodes.face[key]])
    dense = light_direct.segments_blocked(planes, start, lights.sample_point64)
    culled = light_direct.culled_blocked(planes, start, lights.sample_point64,
                                         scene.geometry.lights.count,
                                         (scene.faces.box_min, scene.faces.box_max))
    assert 0.05 < dense.float().mean() < 0.95            # both kinds occur
    assert torch.equal(culled, dense)
