"""IV reduction keeps one link per receiver bin; push-down keeps NP and multiplies links."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from framework.core.config import LinkConfig
from framework.harness.measure.runs import host_link_creation
from tests.conftest import cornell_box


@pytest.mark.parametrize("bins, a_min", [(64, 1 / 16),
                                          pytest.param(256, 1 / 64, marks=pytest.mark.slow)])
def test_iv_keeps_exactly_the_nearest_link_per_receiver_bin(bins, a_min):
    box = cornell_box()
    before, _ = host_link_creation("reference", "cpu", box, LinkConfig(bins, a_min, "ar"))
    result, host = host_link_creation("reference", "cpu", box, LinkConfig(bins, a_min, "iv"))
    recoded = host.recoded
    assert len(np.unique(recoded.dst)) == len(recoded)
    assert result.counts.num_links < result.counts.num_links_before_reduction
    assert (recoded.kind == 0).all()
    assert (recoded.weight >= 1.0).all()


def test_iv_reduction_picks_the_smallest_distance():
    from backends.reference import reduce
    from backends.reference.scene import Recoded
    recoded = Recoded(src=np.array([0, 1, 2, 3]), dst=np.array([5, 5, 5, 7]),
                      kind=np.zeros(4, np.int8), weight=np.ones(4),
                      dist=np.array([0.5, 0.2, 0.2, 0.9]), sender=np.array([4, 3, 1, 0]))
    # 4 patches x 2 front bins: receiver bins 0..7
    scene = SimpleNamespace(geometry=SimpleNamespace(config=SimpleNamespace(front_bins=2)))
    tree = SimpleNamespace(key=np.zeros(4, dtype=np.int64))
    minimum = reduce.write_minimum(scene, tree, recoded)
    keep = reduce.mark_longer_links(recoded, minimum)
    assert keep.tolist() == [False, False, True, True]  # tie at 0.2 goes to sender 1


@pytest.mark.parametrize("method", ["ar", "iv"])
def test_push_down_keeps_patches_and_multiplies_links(method):
    box = cornell_box()
    plain, plain_host = host_link_creation("reference", "cpu", box, LinkConfig(64, 1 / 64, method))
    counts = [plain.counts.num_links_before_reduction]
    for m in (1, 2):
        pushed, host = host_link_creation("reference", "cpu", box, LinkConfig(64, 1 / 64, method, m))
        assert pushed.counts.num_patches == plain.counts.num_patches
        assert np.array_equal(host.tree.key, plain_host.tree.key)
        counts.append(pushed.counts.num_links_before_reduction)
    assert counts[0] < counts[1] < counts[2]


def test_push_down_replaces_inner_receivers_by_their_four_children():
    box = cornell_box()
    config = LinkConfig(64, 1 / 64, "ar")
    _, plain = host_link_creation("reference", "cpu", box, config)
    _, pushed = host_link_creation("reference", "cpu", box, LinkConfig(64, 1 / 64, "ar", 1))
    tree = plain.tree
    compact = {int(k): i for i, k in enumerate(tree.key)}
    expected = set()
    for s, r in plain.links.as_set():
        first = tree.first_child[compact[r]]
        if first < 0:
            expected.add((s, r))
        else:
            expected |= {(s, int(tree.key[first + q])) for q in range(4)}
    assert pushed.links.as_set() == expected
    inner = sum(tree.first_child[compact[r]] >= 0 for _, r in plain.links.as_set())
    assert len(pushed.links) == len(plain.links) + 3 * inner
