"""Recoded weights judged by their form factor's conditioning: a weight off by more than the
tolerance but within the float32 spread of an ill-conditioned form factor is accepted; a real
error on well-conditioned links still fails."""

from __future__ import annotations

import dataclasses

import numpy as np

from framework.core.config import LinkConfig
from framework.core.geometry import SceneGeometry
from framework.core.randomscene import random_scene
from framework.harness.gate.conformance import FORM_FACTOR_ATOL, WEIGHT_RTOL, compare_link_creation
from framework.harness.measure.runs import host_link_creation
from framework.harness.gate import weight_conditioning
from framework.harness.gate.weight_conditioning import float32_spread
from tests.conftest import cornell_box

CONFIG = LinkConfig(16, 1 / 64, "ar")


def _reference(scene, config=CONFIG):
    geometry = SceneGeometry.build(scene, config)
    return geometry, host_link_creation("reference", "cpu", scene, config)[1]


def _with_weights(host, weight):
    return dataclasses.replace(host, recoded=dataclasses.replace(host.recoded, weight=weight))


def test_the_spread_is_relative_rounding_for_most_links_and_large_for_a_few():
    geometry, host = _reference(random_scene(62, 20))
    recoded = host.recoded
    spread = float32_spread(geometry, host.tree, recoded.src, recoded.dst)
    relative = spread / np.abs(recoded.weight)
    assert np.median(relative) < WEIGHT_RTOL / 4
    assert spread.shape == recoded.weight.shape and np.all(spread >= 0)


def test_a_weight_within_its_spread_is_accepted_and_one_beyond_fails():
    geometry, host = _reference(random_scene(62, 20))
    recoded = host.recoded
    spread = float32_spread(geometry, host.tree, recoded.src, recoded.dst)
    cosine = geometry.bins.cosine_weight[recoded.dst % CONFIG.front_bins]
    tolerance = WEIGHT_RTOL * np.abs(recoded.weight) + FORM_FACTOR_ATOL * np.pi / cosine
    worst = int(np.argmax(spread - tolerance))
    assert spread[worst] > 1.2 * tolerance[worst], "the scene should hold an ill-conditioned link"
    moved = recoded.weight.copy()
    moved[worst] += (tolerance[worst] + spread[worst]) / 2   # beyond the tolerance, within the spread
    result = compare_link_creation(_with_weights(host, moved), host, geometry=geometry)
    assert result.ok, result
    assert any("float32 spread (accepted)" in note for note in result.notes)


def test_a_real_weight_error_on_well_conditioned_links_still_fails():
    geometry, host = _reference(cornell_box())
    weight = host.recoded.weight * 1.01
    result = compare_link_creation(_with_weights(host, weight), host, geometry=geometry)
    assert not result.ok
    assert "recoded.weight" in str(result)


def _t_junction():
    """A desk's modesty panel under its top (from the shipped building floor): the panel's
    plane holds the top's centre, which lies on the panel's top edge."""
    from framework.core.scene import Face, Scene

    grey = (0.35, 0.36, 0.38)
    panel = Face("panel", (5.159999999999999, 0.7500000000000001, 12.32),
                 (0.0, 0.19999999999999996, 0.0), (0.08000000000000096, 0.0, 0.0), grey)
    top = Face("top_underside", (4.9, 0.9500000000000001, 12.3), (0.5999999999999996, 0.0, 0.0),
               (0.0, 0.0, 0.03999999999999915), grey)
    return Scene(faces=(panel, top), source="t-junction")


def test_a_form_factor_that_jumps_at_its_exact_geometry_is_accepted_at_the_jump(monkeypatch):
    """The top's centre lies in the panel's plane, on its edge: F is 0 there and 0.5 a float32
    rounding away from the plane (the panel then fills a quarter of the view). A float32
    backend's 0.5 is within the spread (the centre moved along each axis); the random moves
    alone rarely find it, since it needs the edge's height kept exactly."""
    geometry, host = _reference(_t_junction(), LinkConfig(16, 1 / 4, "ar"))  # the floor's
    recoded = host.recoded
    half = geometry.config.front_bins
    receiver_face = geometry.tree.offset[1]
    at_edge = np.flatnonzero((host.tree.key[recoded.dst // half] == receiver_face)
                             & (host.tree.key[recoded.src // half] == geometry.tree.offset[0]))
    assert at_edge.size == 1 and recoded.weight[at_edge[0]] == 0.0
    link = at_edge[0]
    jumped = np.pi * 0.5 / geometry.bins.cosine_weight[recoded.dst[link] % half]
    # the axis moves alone reach the jump, whatever the random moves draw
    monkeypatch.setattr(weight_conditioning, "PERTURBATIONS", 0)
    spread = float32_spread(geometry, host.tree, recoded.src[[link]], recoded.dst[[link]])
    assert spread[0] >= 0.99999 * jumped
    moved = recoded.weight.copy()
    moved[link] = jumped  # the limit itself: within the spread and the tolerance
    result = compare_link_creation(_with_weights(host, moved), host, geometry=geometry)
    assert result.ok, result
    assert any("float32 spread (accepted)" in note for note in result.notes)
