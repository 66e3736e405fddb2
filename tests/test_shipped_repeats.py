"""The shipped quick scenarios measure enough repetitions for ``compare``'s rank test to
decide at its level: two ``smoke`` or ``default`` runs can be compared."""

from __future__ import annotations

import pytest

from framework.harness.sweep.scenario import load_scenario, resolve
from framework.report.compare import ALPHA
from framework.report.significance import repetitions_needed, smallest_p


@pytest.mark.parametrize("name", ["smoke", "default"])
def test_a_shipped_scenario_takes_repeats_the_rank_test_can_decide_with(name):
    repeats = load_scenario(resolve(name)).measure.repeats
    needed = repetitions_needed(ALPHA)
    assert repeats >= needed, f"{name}: measure.repeats {repeats}, expected at least {needed}"
    assert smallest_p(repeats, repeats) <= ALPHA / 5  # a margin for the false-discovery control
