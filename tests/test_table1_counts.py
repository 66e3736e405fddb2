"""Table 1's counts on the canonical box: deterministic, and near the paper's.

The spec was calibrated so that AR lands within about 20 % of the paper and IV within 35 %.
"""

from __future__ import annotations

import pytest

from framework.core.config import LinkConfig
from framework.harness.measure.runs import host_link_creation
from framework.report.paper import paper_row
from tests.conftest import cornell_box

# The largest case takes seconds on 2 cores: marked slow.
CASES = [pytest.param(bins, a_min, method,
                      marks=[pytest.mark.slow] if (bins, a_min) == (256, 1 / 64) else [])
         for bins in (64, 256) for a_min in (1 / 16, 1 / 64) for method in ("ar", "iv")]
# Counts of the reference on the canonical box (NP, NL); a change here is a change of the spec.
EXPECTED = {
    (64, 1 / 16, "ar"): (560, 13844), (64, 1 / 16, "iv"): (560, 7526),
    (64, 1 / 64, "ar"): (1688, 32326), (64, 1 / 64, "iv"): (1664, 18525),
    (256, 1 / 16, "ar"): (560, 69361), (256, 1 / 16, "iv"): (560, 32107),
    (256, 1 / 64, "ar"): (2256, 212650), (256, 1 / 64, "iv"): (2256, 102006),
}


@pytest.mark.parametrize("bins, a_min, method", CASES)
def test_counts_are_deterministic_and_near_the_paper(bins, a_min, method):
    config = LinkConfig(bins, a_min, method)
    runs = [host_link_creation("reference", "cpu", cornell_box(), config) for _ in range(2)]
    (first, first_host), (second, second_host) = runs
    assert first.counts == second.counts
    assert first_host.links.as_set() == second_host.links.as_set()
    assert (first.counts.num_patches, first.counts.num_links) == EXPECTED[(bins, a_min, method)]
    paper = paper_row(bins, a_min, method)
    tolerance = 0.2 if method == "ar" else 0.35
    assert abs(first.counts.num_links / paper["NL"] - 1) < tolerance
    assert abs(first.counts.num_patches / paper["NP"] - 1) < 0.2
