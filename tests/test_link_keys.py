"""Link sets compared by sorted keys (``LinkSet.same_links``) and by the gate's count of
differing links, without Python sets: order does not matter, duplicates and differences do."""

import numpy as np

from framework.core.outputs import LinkSet
from framework.harness.gate.comparison import Comparison
from framework.harness.gate.conformance import compare_link_sets


def _links(pairs) -> LinkSet:
    array = np.array(pairs, np.int64).reshape(-1, 2)
    return LinkSet(array[:, 0], array[:, 1])


def test_same_links_ignores_order():
    rng = np.random.default_rng(3)
    pairs = rng.integers(0, 2**31 - 1, (1000, 2))
    pairs = pairs[np.unique(pairs[:, 0] * 2**31 + pairs[:, 1], return_index=True)[1]]
    shuffled = pairs[rng.permutation(len(pairs))]
    assert _links(pairs).same_links(_links(shuffled))


def test_same_links_tells_differences_and_duplicates():
    base = _links([(1, 2), (2, 1), (5, 7)])
    assert not base.same_links(_links([(1, 2), (2, 1), (5, 8)]))
    assert not base.same_links(_links([(1, 2), (2, 1)]))
    # the receiver's high bits do not alias the sender's
    assert not _links([(1, 0)]).same_links(_links([(0, 2**31 - 1)]))
    twice = _links([(1, 2), (1, 2)])
    assert not twice.same_links(twice)


def test_compare_link_sets_counts_the_symmetric_difference_and_duplicates():
    want = _links([(i, i + 1) for i in range(5000)])
    got = _links([(i, i + 1) for i in range(2, 5000)] + [(9, 9), (8, 8)])
    result = Comparison()
    compare_link_sets(got, want, result)
    assert result.mismatched_links == 4 and result.ok  # within the budget of 5
    result = Comparison()
    compare_link_sets(_links([(i, i + 1) for i in range(10, 5000)]), want, result)
    assert result.mismatched_links == 10 and not result.ok
    result = Comparison()
    compare_link_sets(_links([(i, i + 1) for i in range(5000)] + [(0, 1)]), want, result)
    assert result.mismatched_links == 0 and not result.ok
    assert any("1 duplicates" in why for why in result.notes)
