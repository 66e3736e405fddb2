"""The light gate checks every measured point, the headline sizes included, and where the link
gate accepted near-ties it expects the reference's light on the backend's links."""

from __future__ import annotations

import dataclasses
from types import SimpleNamespace

from backends.reference.refine import CULL
from framework.core.config import LinkConfig
from framework.core.geometry import SceneGeometry
from framework.core.outputs import LightField
from framework.harness.gate.conformance import Comparison, compare_link_creation
from framework.harness.measure.light import light_gate, reference_light
from framework.harness.measure.runs import host_link_creation
from tests.test_near_ties import TIE, _root, planted, tip_scene

CONFIG = LinkConfig(16, 1 / 16, "ar")
BOUNCES = 2


def _brighter(field: LightField, factor: float) -> LightField:
    return dataclasses.replace(field, exitant=field.exitant * factor)


def _creation(num_links: int):
    return SimpleNamespace(counts=SimpleNamespace(num_links=num_links))


def test_a_point_of_a_million_links_is_checked():
    geometry = SceneGeometry.build(tip_scene(TIE), CONFIG)
    want = reference_light(geometry.scene, CONFIG, BOUNCES)
    good, bad = Comparison(), Comparison()
    light_gate(geometry, _creation(1_090_000), want, BOUNCES, good)
    light_gate(geometry, _creation(1_090_000), _brighter(want, 1.1), BOUNCES, bad)
    assert good.ok and good.notes == []
    assert not bad.ok and "light.exitant" in str(bad)


def test_after_an_accepted_near_tie_the_light_is_the_reference_on_the_backend_links():
    geometry = SceneGeometry.build(tip_scene(TIE), CONFIG)
    _, want = host_link_creation("reference", "cpu", geometry.scene, CONFIG)
    got = planted(geometry, want, _root(geometry, "tip", "floor"), CULL)
    gate = compare_link_creation(got, want, geometry=geometry)
    assert gate.ok and gate.retraced is not None, str(gate)
    expected = gate.retraced.light(BOUNCES)
    light_gate(geometry, _creation(len(got.links)), expected, BOUNCES, gate)
    assert gate.ok, str(gate)
    wrong = compare_link_creation(got, want, geometry=geometry)
    light_gate(geometry, _creation(len(got.links)), _brighter(expected, 1.01), BOUNCES, wrong)
    assert not wrong.ok and "light.exitant" in str(wrong)
