"""Every backend against the reference, stage outputs compared as host arrays.

Tolerances are those of framework.harness.gate.conformance (link sets as sets, each difference traced
to a near-tie oracle decision, trees exactly, weights within 2e-4 relative or 1e-6 in form-factor
units, sliver outliers counted).
"""

from __future__ import annotations

import functools

import pytest

from framework.core.config import LinkConfig
from framework.core.geometry import SceneGeometry
from framework.core.randomscene import random_scene
from framework.harness.gate.conformance import compare_link_creation
from framework.harness.measure.runs import host_link_creation
from tests.conftest import cornell_box

BOX_CONFIGS = [LinkConfig(64, 1 / 16, "ar"), LinkConfig(64, 1 / 64, "iv"),
               LinkConfig(256, 1 / 16, "ar"), LinkConfig(64, 1 / 64, "ar", push_down=1),
               pytest.param(LinkConfig(256, 1 / 256, "ar"), marks=pytest.mark.slow),
               LinkConfig(64, 1 / 1024, "ar")]
RANDOM_SEEDS = [1, 2, 3]


@functools.cache
def reference(scene_key: str, config: LinkConfig):
    scene = cornell_box() if scene_key == "box" else random_scene(int(scene_key))
    return host_link_creation("reference", "cpu", scene, config)[1]


def _check(other_backend_device, scene_key, config):
    name, device = other_backend_device
    scene = cornell_box() if scene_key == "box" else random_scene(int(scene_key))
    _, got = host_link_creation(name, device, scene, config)
    geometry = SceneGeometry.build(scene, config)
    result = compare_link_creation(got, reference(scene_key, config), geometry=geometry)
    assert result.ok, str(result)


@pytest.mark.parametrize("config", BOX_CONFIGS, ids=lambda c: c.label().replace(" ", "_")
                         if isinstance(c, LinkConfig) else None)
def test_box_matches_reference(other_backend_device, config):
    _check(other_backend_device, "box", config)


@pytest.mark.parametrize("seed", RANDOM_SEEDS)
@pytest.mark.parametrize("method", ["ar", "iv"])
def test_random_scene_matches_reference(other_backend_device, seed, method):
    _check(other_backend_device, str(seed), LinkConfig(64, 1 / 64, method))
