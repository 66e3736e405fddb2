"""The gate's bin ties (``harness.gate.bin_ties``): a recoded link whose bin differs from the
reference's is accepted only where the reference's float64 direction lies within float32
rounding of that bin's boundary and the bin is the neighbouring one; recoded links are matched
link by link, whatever their order."""

from __future__ import annotations

import dataclasses
import functools

import numpy as np
import pytest

from backends.reference.scene import ReferenceScene
from framework.core.config import LinkConfig
from framework.core.geometry import SceneGeometry
from framework.harness.gate.bin_ties import _near_boundary, bin_ties
from framework.harness.gate.comparison import Comparison
from framework.harness.gate.conformance import compare_recoded
from framework.harness.measure.runs import host_link_creation
from tests.conftest import cornell_box

CONFIG = LinkConfig(16, 1 / 16, "ar")
K = 2   # 16 bins: n = 4 k^2


@functools.cache
def _reference():
    """The box's reference link creation, its geometry and the bin ties of its links."""
    scene = cornell_box()
    geometry = SceneGeometry.build(scene, CONFIG)
    host = host_link_creation("reference", "cpu", scene, CONFIG)[1]
    half = CONFIG.front_bins
    recoded, tree = host.recoded, host.tree
    ties = bin_ties(ReferenceScene(geometry), tree.key[recoded.src // half],
                    tree.key[recoded.dst // half])
    return geometry, host, ties


def _compare(got, geometry, host) -> Comparison:
    result = Comparison()
    compare_recoded(got, host.recoded, result, geometry.bins.cosine_weight, geometry, host.tree)
    return result


def _with_dst_bins(recoded, index: np.ndarray, bins: np.ndarray):
    half = CONFIG.front_bins
    dst = recoded.dst.copy()
    dst[index] = dst[index] // half * half + bins
    return dataclasses.replace(recoded, dst=dst)


def _neighbour(fb: np.ndarray, step: int) -> np.ndarray:
    """The front bin ``step`` sectors around from ``fb``, in the same band."""
    return fb // (2 * K) * 2 * K + (fb % (2 * K) + step) % (2 * K)


def test_the_box_has_receiver_bins_on_a_boundary_and_most_bins_are_not():
    _, host, ties = _reference()
    assert 0 < ties.receiver.sum() < 0.5 * len(host.recoded)


def test_a_tied_receiver_bin_moved_to_its_neighbour_is_accepted():
    geometry, host, ties = _reference()
    index = np.flatnonzero(ties.receiver)[:5]
    fb = host.recoded.dst[index] % CONFIG.front_bins
    result = _compare(_with_dst_bins(host.recoded, index, _neighbour(fb, 1)), geometry, host)
    assert result.ok, str(result)
    assert any("recoded bins: 5 of" in note for note in result.notes)


def test_an_untied_receiver_bin_that_differs_fails():
    geometry, host, ties = _reference()
    index = np.flatnonzero(~ties.receiver & ~ties.kind)[:1]
    fb = host.recoded.dst[index] % CONFIG.front_bins
    result = _compare(_with_dst_bins(host.recoded, index, _neighbour(fb, 1)), geometry, host)
    assert not result.ok
    assert any(note.startswith("recoded.dst: 1 of") for note in result.notes)


def test_a_tied_bin_moved_past_its_neighbour_fails():
    geometry, host, ties = _reference()
    index = np.flatnonzero(ties.receiver & ~ties.kind)[:1]
    fb = host.recoded.dst[index] % CONFIG.front_bins
    result = _compare(_with_dst_bins(host.recoded, index, _neighbour(fb, 2)), geometry, host)
    assert not result.ok


def test_recoded_links_are_matched_link_by_link_in_any_order():
    geometry, host, _ = _reference()
    shuffled = host.recoded.take(np.random.default_rng(3).permutation(len(host.recoded)))
    result = _compare(shuffled, geometry, host)
    assert result.ok and not any("recoded bins" in note for note in result.notes)


@pytest.mark.parametrize(("x", "y", "near"), [(0.0, -0.6, True), (1e-13, -0.6, True),
                                              (0.3, -0.6, False), (-0.3, 0.4, False)])
def test_a_direction_on_a_sector_boundary_is_near_it(x, y, near):
    """At k = 2 the sectors of phi are quarter turns, so x = 0 is a boundary; band values
    (z + 1) k are kept off their integers here."""
    z = np.sqrt(1.0 - x * x - y * y)
    frame = tuple(np.eye(3)[None, i] for i in range(3))
    got = _near_boundary(np.array([[x, y, z]]), frame, K, np.array([1e-9]))
    assert bool(got[0]) is near
