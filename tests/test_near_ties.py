"""The gate counts decisions, not links (framework.harness.gate.conformance with geometry).

The scene holds a near-tie by construction: a sender face ("tip") stands below a floor, its
highest edge ``margin`` above the floor's plane tolerance eps, so the root link tip -> floor is
kept by the float64 reference while a float32 backend may cull it, with its whole subtree.
A "backend" result is planted by forcing one oracle decision of the reference and running the
reference's later stages on the links that follow (``harness.gate.retrace``), as a float32 backend
that went the other way would produce them.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from backends.reference.refine import CULL, FINAL, SPLIT_SENDER
from framework.core.config import LinkConfig
from framework.core.geometry import EPS_RELATIVE_TO_DIAGONAL, SceneGeometry
from framework.core.outputs import LinkSet
from framework.core.scene import Face, Light, Scene
from framework.harness.gate.conformance import HostLinkCreation, compare_link_creation
from framework.harness.gate.decision_trace import Tracer
from framework.harness.gate.near_ties import NEAR_TIE_ULPS, ROUNDING_UNIT, evaluate
from framework.harness.gate.retrace import retrace
from framework.harness.measure.runs import host_link_creation

GREY = (0.5, 0.5, 0.5)
TIE = 1e-8        # m above eps: float64 keeps the link, float32 cannot tell
REAL = 1e-4       # m: a margin no float32 rounding reaches
CONFIGS = [LinkConfig(16, 1 / 16, "iv"), LinkConfig(64, 1 / 64, "ar"),
           LinkConfig(16, 1 / 16, "ar", push_down=1)]


def tip_scene(margin: float) -> Scene:
    """Floor z = 0 (unit square, facing +z), the tip (x in [0.2, 0.8] at y = 0.5, z from -0.5
    to eps + margin, facing -y), a wall at x = 1.2 facing -x and a light above the floor."""
    top = 2e-5
    for _ in range(60):  # eps depends on the pair's box, which the tip's top edge extends
        top = EPS_RELATIVE_TO_DIAGONAL * math.sqrt(2.0 + (0.5 + top) ** 2) + margin
    faces = (Face("floor", (0.0, 0.0, 0.0), (1.0, 0.0, 0.0), (0.0, 1.0, 0.0), GREY),
             Face("tip", (0.2, 0.5, -0.5), (0.6, 0.0, 0.0), (0.0, 0.0, 0.5 + top), GREY),
             Face("wall", (1.2, 0.0, 0.0), (0.0, 0.0, 1.0), (0.0, 1.0, 0.0), GREY))
    light = Light("light", (0.4, 0.4, 0.9), (0.0, 0.2, 0.0), (0.2, 0.0, 0.0), (10.0, 10.0, 10.0))
    return Scene(faces=faces, lights=(light,), source=f"<tip {margin:g} above eps>")


def _root(geometry: SceneGeometry, sender: str, receiver: str) -> tuple[int, int]:
    names = [f.name for f in geometry.scene.faces]
    offset = geometry.tree.offset
    return int(offset[names.index(sender)]), int(offset[names.index(receiver)])


def planted(geometry: SceneGeometry, want: HostLinkCreation, node: tuple[int, int],
            decision: int) -> HostLinkCreation:
    """The reference's result with ``decision`` forced at ``node`` (a link it visits)."""
    tracer = Tracer(geometry, None)
    reference = tracer.refine_from(list(zip(*(k.tolist() for k in geometry.initial_links))))
    forced = {node} if decision == FINAL else set()
    if decision not in (CULL, FINAL):
        forced = tracer.refine_from(tracer.children(node, decision))
    kept = sorted((reference - tracer.refine_from([node])) | forced)
    assert kept != sorted(reference)
    return retrace(geometry, np.array([s for s, _ in kept]), np.array([r for _, r in kept])).host


@pytest.fixture(scope="module", params=CONFIGS, ids=lambda c: c.label().replace(" ", "_"))
def tie(request):
    config = request.param
    geometry = SceneGeometry.build(tip_scene(TIE), config)
    _, want = host_link_creation("reference", "cpu", geometry.scene, config)
    return geometry, want


def test_the_tip_is_a_near_tie_of_the_stated_bound(tie):
    geometry, _ = tie
    ev = evaluate(Tracer(geometry, None).scene, *_root(geometry, "tip", "floor"))
    height = ev.comparisons[0]
    assert height.name == "sender height" and not height.holds      # float64 keeps the link
    assert height.margin == pytest.approx(TIE, rel=1e-3)
    assert height.bound == pytest.approx(NEAR_TIE_ULPS * ROUNDING_UNIT * (1.0 + height.threshold))
    assert CULL in ev.alternatives and ev.decision != CULL


def test_a_near_tie_decided_the_other_way_is_accepted(tie):
    geometry, want = tie
    got = planted(geometry, want, _root(geometry, "tip", "floor"), CULL)
    differ = len(got.links.as_set() ^ want.links.as_set())
    result = compare_link_creation(got, want, geometry=geometry)
    assert result.ok, str(result)
    assert result.near_tie_links == differ > 1 and result.mismatched_links == 0
    assert "near-tie" in result.notes[0] and "sender height" in result.notes[0]
    assert "backend absent; reference present" in result.notes[0] or (
        "backend present, sender bin" in result.notes[0] and "reference absent" in result.notes[0])


def test_without_geometry_the_same_cascade_is_counted_against_the_budget(tie):
    geometry, want = tie
    got = planted(geometry, want, _root(geometry, "tip", "floor"), CULL)
    result = compare_link_creation(got, want)
    assert not result.ok and "near-tie budget" in str(result)


def test_a_flipped_decision_with_a_real_margin_fails(tie):
    geometry, want = tie
    node = _root(geometry, "floor", "wall")
    assert evaluate(Tracer(geometry, None).scene, *node).alternatives == {}
    got = planted(geometry, want, node, CULL)
    result = compare_link_creation(got, want, geometry=geometry)
    assert not result.ok and result.mismatched_links > 0
    message = str(result)
    assert "not a near-tie" in message and f"traced to link {node[0]}->" in message
    assert "backend absent; reference present, " in message
    assert ("sender bin" in message and "weight" in message) or "IV reduction" in message


def _with_links(host: HostLinkCreation, sender: np.ndarray, receiver: np.ndarray):
    return dataclasses.replace(host, links=LinkSet(sender, receiver))


def test_one_missing_link_fails_and_is_shown(tie):
    geometry, want = tie
    got = _with_links(want, want.links.sender[1:], want.links.receiver[1:])
    result = compare_link_creation(got, want, geometry=geometry)
    assert not result.ok and result.mismatched_links == 1
    link = f"{want.links.sender[0]} (face"
    assert "not a near-tie" in str(result) and link in str(result)
    assert "backend absent; reference present, " in str(result)


def test_one_extra_link_fails_and_is_shown(tie):
    geometry, want = tie
    tracer = Tracer(geometry, None)
    splittable = np.flatnonzero(geometry.tree.levels[
        np.searchsorted(geometry.tree.offset, want.links.sender, side="right") - 1] > 0)
    final = (int(want.links.sender[splittable[0]]), int(want.links.receiver[splittable[0]]))
    extra = tracer.children(final, SPLIT_SENDER)[0]
    got = _with_links(want, np.append(want.links.sender, extra[0]),
                      np.append(want.links.receiver, extra[1]))
    result = compare_link_creation(got, want, geometry=geometry)
    assert not result.ok and "not a near-tie" in str(result)
    assert f"{extra[0]} (face" in str(result) and "reference absent" in str(result)


def test_a_weight_mismatch_shows_both_sides(tie):
    geometry, want = tie
    weight = want.recoded.weight.copy()
    weight[:] *= 1.5
    got = dataclasses.replace(want, recoded=dataclasses.replace(want.recoded, weight=weight))
    result = compare_link_creation(got, want, geometry=geometry)
    assert not result.ok
    assert "worst relative error 0.5: backend src" in str(result) and "; reference src" in str(result)


@pytest.mark.parametrize("method", ["ar", "iv"])
def test_float32_backends_pass_the_gate_on_the_tie(other_backend_device, method):
    name, device = other_backend_device
    config = LinkConfig(16, 1 / 16, method)
    geometry = SceneGeometry.build(tip_scene(TIE), config)
    _, want = host_link_creation("reference", "cpu", geometry.scene, config)
    _, got = host_link_creation(name, device, geometry.scene, config)
    result = compare_link_creation(got, want, geometry=geometry)
    assert result.ok, str(result)
