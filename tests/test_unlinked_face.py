"""A face that no link names is still in the compact tree (its root), lit directly and drawn:
on every backend, staged and fast (docs/spec-choices.md, "Every face's root")."""

from __future__ import annotations

import numpy as np
import pytest

from framework.core.config import LinkConfig
from framework.core.registry import create_backend
from framework.core.scene import scene_from_dict
from framework.harness.measure.runs import light_run

# Face a looks at the light only; face b lies behind a's plane, facing away from a, so the pair
# is culled both ways and neither face has a link.
SCENE = {
    "faces": [
        {"name": "a", "origin": [0, 0, 0], "u": [1, 0, 0], "v": [0, 1, 0],
         "albedo": [0.5, 0.5, 0.5]},
        {"name": "b", "origin": [0, 0, -1], "u": [0, 1, 0], "v": [1, 0, 0],
         "albedo": [0.5, 0.5, 0.5]},
    ],
    "lights": [{"name": "l", "origin": [0.4, 0.4, 0.5], "u": [0, 0.2, 0], "v": [0.2, 0, 0],
                "radiance": [1, 1, 1]}],
    "camera": {"position": [0.5, 0.5, 3.0], "look_at": [0.5, 0.5, 0.0], "width": 32,
               "height": 32},
}
CONFIG = LinkConfig(16, 1 / 4, "ar")


@pytest.fixture(scope="module")
def scene():
    return scene_from_dict(SCENE, "unlinked.yaml")


def test_the_reference_keeps_every_face_root_and_lights_the_unlinked_face(scene):
    run = light_run(create_backend("reference", "cpu"), scene, CONFIG, bounces=1)
    assert len(run.host.links.as_set()) == 0
    tree = run.host.tree
    roots = run.creation.scene.geometry.tree.offset[:-1]
    assert tree.key.tolist() == roots.tolist() and np.all(tree.level == 0)
    assert np.all(run.field.direct[0] > 0), "face a faces the light: lit directly"
    assert np.all(run.field.direct[1] == 0), "face b sees no light"


def test_every_backend_lights_the_unlinked_face(backend_device, scene):
    name, device = backend_device
    want = light_run(create_backend("reference", "cpu"), scene, CONFIG, bounces=1)
    for mode in ("staged", "fast"):
        got = light_run(create_backend(name, device), scene, CONFIG, bounces=1, mode=mode)
        assert got.host.tree.num_patches == want.host.tree.num_patches == 2, mode
        np.testing.assert_allclose(got.field.direct, want.field.direct, rtol=1e-4, atol=1e-6)
        assert got.field.direct[0].max() > 0, f"{name}:{device} {mode}: face a is black"
