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
from framework.harness.gate.weight_conditioning import float32_spread
from tests.conftest import cornell_box

CONFIG = LinkConfig(16, 1 / 64, "ar")


def _reference(scene):
    geometry = SceneGeometry.build(scene, CONFIG)
    return geometry, host_link_creation("reference", "cpu", scene, CONFIG)[1]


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
