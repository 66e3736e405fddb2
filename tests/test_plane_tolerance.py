"""The oracle's plane tolerance is taken per face pair (ALGORITHM.md 4): a tiny face far away
changes no link among the others, on every backend; scenes of very different scales warn.

The far face is a 1 cm tile 100 km from the canonical box. Edge-on (its plane through the box's
mid-height), every link to or from it is culled by its own pair's tolerance (1e-5 of 100 km is
1 m), so the box's links must be exactly those without it, and the tree only one patch larger:
the tile's root, which the compact tree keeps for every face (docs/spec-choices.md). Facing the
box, it gets links of its own, and the links among the box's faces must still be exactly the
box's.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import warnings

import numpy as np
import pytest

from framework.core.config import LinkConfig
from framework.core.errors import ScaleWarning
from framework.core.geometry import EPS_RELATIVE_TO_DIAGONAL, SceneGeometry, face_arrays
from framework.core.scene import Face, Scene
from framework.harness.gate.conformance import compare_link_creation
from framework.harness.measure.runs import host_link_creation
from tests.conftest import cornell_box

FAR = 1e5           # m
TILE = 0.01         # m
CONFIGS = [LinkConfig(16, 1 / 16, "ar"), LinkConfig(64, 1 / 16, "iv")]
GREY = (0.5, 0.5, 0.5)


def _with_tile(u: tuple, v: tuple, source: str) -> Scene:
    box = cornell_box()
    tile = Face(name="far_tile", origin=(FAR, 0.5, 0.5), u=u, v=v, albedo=GREY)
    return dataclasses.replace(box, faces=box.faces + (tile,), source=source)


def edge_on_scene() -> Scene:
    """The box and a tile at x = 100 km whose plane y = 0.5 holds the box within 0.5 m."""
    return _with_tile((0.0, 0.0, TILE), (TILE, 0.0, 0.0), "<box and an edge-on far tile>")


def facing_scene() -> Scene:
    """The box and a tile at x = 100 km facing it (normal -x)."""
    return _with_tile((0.0, 0.0, TILE), (0.0, TILE, 0.0), "<box and a far tile facing it>")


def _quiet(name: str, device: str, scene: Scene, config: LinkConfig):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ScaleWarning)
        return host_link_creation(name, device, scene, config)


@functools.cache
def reference(scene_key: str, config: LinkConfig):
    scene = {"box": cornell_box, "edge_on": edge_on_scene, "facing": facing_scene}[scene_key]()
    return _quiet("reference", "cpu", scene, config)


def _counts(created) -> tuple[int, int]:
    return created.counts.num_patches, created.counts.num_links


def _with_the_tile_root(created) -> tuple[int, int]:
    """The box's counts with the edge-on tile's root added (a patch, no link)."""
    return created.counts.num_patches + 1, created.counts.num_links


@pytest.mark.parametrize("config", CONFIGS, ids=lambda c: c.label().replace(" ", "_"))
def test_reference_counts_ignore_an_edge_on_far_face(config):
    box, box_host = reference("box", config)
    far, far_host = reference("edge_on", config)
    assert _counts(far) == _with_the_tile_root(box)
    assert far_host.links.as_set() == box_host.links.as_set()


@pytest.mark.parametrize("config", CONFIGS, ids=lambda c: c.label().replace(" ", "_"))
def test_reference_links_among_the_box_ignore_a_far_face_facing_it(config):
    _, box_host = reference("box", config)
    _, far_host = reference("facing", config)
    box_tree = SceneGeometry.build(cornell_box(), config).tree.size
    among_box = {(s, r) for s, r in far_host.links.as_set() if s < box_tree and r < box_tree}
    assert among_box == box_host.links.as_set()
    assert len(far_host.links) > len(among_box)      # the tile has links of its own


@pytest.mark.parametrize("config", CONFIGS, ids=lambda c: c.label().replace(" ", "_"))
def test_backend_counts_ignore_an_edge_on_far_face(other_backend_device, config):
    name, device = other_backend_device
    got, got_host = _quiet(name, device, edge_on_scene(), config)
    _, want_host = reference("edge_on", config)
    result = compare_link_creation(got_host, want_host,
                                   SceneGeometry.build(cornell_box(), config).bins.cosine_weight)
    assert result.ok, str(result)
    assert _counts(got) == _with_the_tile_root(reference("box", config)[0])


def _two_faces(far_origin: tuple) -> Scene:
    return Scene(faces=(Face("floor", (0.0, 0.0, 0.0), (1.0, 0.0, 0.0), (0.0, 1.0, 0.0), GREY),
                        Face("lid", (0.0, 0.0, 2.0), (0.0, 1.0, 0.0), (1.0, 0.0, 0.0), GREY),
                        Face("skew", (3.0, 0.0, 0.0), (1.0, 1.0, 0.0), (-2.0, 0.0, 1.0), GREY),
                        Face("far", far_origin, (TILE, 0.0, 0.0), (0.0, TILE, 0.0), GREY)))


def test_pair_tolerance_is_the_diagonal_of_the_two_faces_box():
    faces = face_arrays(_two_faces((FAR, 0.0, 0.0)))
    # skew's corners (3,0,0), (4,1,0), (1,0,1), (2,1,1): box [1, 4] x [0, 1] x [0, 1];
    # with floor's [0, 1] x [0, 1] x 0: [0, 4] x [0, 1] x [0, 1], diagonal sqrt(18)
    np.testing.assert_array_equal(faces.box_min[2], [1.0, 0.0, 0.0])
    np.testing.assert_array_equal(faces.box_max[2], [4.0, 1.0, 1.0])
    sender, receiver = np.array([0, 1, 0, 2]), np.array([1, 0, 2, 0])
    eps = faces.pair_eps(sender, receiver)
    expected = EPS_RELATIVE_TO_DIAGONAL * np.array([math.sqrt(6.0), math.sqrt(6.0),
                                                    math.sqrt(18.0), math.sqrt(18.0)])
    np.testing.assert_allclose(eps, expected, rtol=1e-14)
    moved = face_arrays(_two_faces((-FAR, FAR, FAR)))
    np.testing.assert_array_equal(moved.pair_eps(sender, receiver), eps)
    assert faces.pair_eps(np.array([0]), np.array([3]))[0] > 0.9   # 1e-5 of ~100 km


def _scale_warnings(scene: Scene) -> list[warnings.WarningMessage]:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        SceneGeometry.build(scene, LinkConfig(16, 1 / 16, "ar"))
    return [w for w in caught if issubclass(w.category, ScaleWarning)]


def test_a_far_tiny_face_warns_in_one_line_naming_the_file_and_faces():
    scene = edge_on_scene()
    [warning] = _scale_warnings(scene)
    message = str(warning.message)
    assert warning.filename == scene.source
    assert "faces[16](far_tile)" in message and "faces[4](left)" in message
    shown = warnings.formatwarning(warning.message, warning.category, warning.filename,
                                   warning.lineno, None)
    assert shown.count("\n") == 1 and shown.startswith(scene.source)


def test_faces_of_very_different_sizes_warn():
    scene = Scene(faces=(Face("wall", (0.0, 0.0, 0.0), (1.0, 0.0, 0.0), (0.0, 1.0, 0.0), GREY),
                         Face("speck", (0.5, 0.5, 0.5), (5e-5, 0.0, 0.0), (0.0, 0.0, 5e-5),
                              GREY)),
                  source="specks.yaml")
    [warning] = _scale_warnings(scene)
    assert "faces[1](speck)" in str(warning.message)
    assert "faces[0](wall) is 1.41 m" in str(warning.message)
    # the tolerance of their pair (1e-5 of its box) concerns every backend, float64 too
    assert "plane tolerance of their pair is 1.5e-05 m on every backend" in str(warning.message)


def test_the_box_does_not_warn():
    assert _scale_warnings(cornell_box()) == []
