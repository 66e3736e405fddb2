"""Breadth-first data-parallel refinement == the classic recursive formulation."""

from __future__ import annotations

import pytest

from framework.core.config import LinkConfig
from framework.core.geometry import SceneGeometry
from framework.core.randomscene import random_scene
from framework.core.treeindex import decode
from framework.harness.measure.runs import host_link_creation
from tests.conftest import cornell_box
from tests.recursive import recursive_links


def _as_patches(geometry, links):
    s = zip(*(x.tolist() for x in decode(geometry.tree, links.sender)))
    r = zip(*(x.tolist() for x in decode(geometry.tree, links.receiver)))
    return list(zip(s, r))


@pytest.mark.parametrize("scene_name, config", [
    ("box", LinkConfig(16, 1 / 16, "ar")),
    ("box", LinkConfig(64, 1 / 16, "iv")),
    ("random", LinkConfig(36, 1 / 64, "ar")),
    ("random", LinkConfig(64, 1 / 64, "iv")),
])
def test_breadth_first_equals_recursive(scene_name, config):
    scene = cornell_box() if scene_name == "box" else random_scene(7, num_faces=6)
    geometry = SceneGeometry.build(scene, config)
    expected = recursive_links(geometry)
    _, host = host_link_creation("reference", "cpu", scene, config)
    got = _as_patches(geometry, host.links)
    assert len(expected) > 100
    assert len(got) == len(set(got)), "breadth-first produced duplicate links"
    assert set(got) == set(expected)
