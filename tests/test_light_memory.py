"""The light-memory model: bin counts per stage and bytes of the dense and sparse storage."""

from __future__ import annotations

import numpy as np
import pytest

from framework.core.config import LinkConfig
from framework.core.registry import create_backend
from framework.harness.measure.runs import link_creation
from framework.harness.models.light_memory import (
    MIB,
    VALUE_BYTES,
    level_memory,
    light_megabytes,
    totals,
)
from tests.conftest import cornell_box


@pytest.mark.parametrize("method", ["ar", "iv"])
def test_counts_and_bytes_add_up(method):
    config = LinkConfig(64, 1 / 16, method)
    _, host = link_creation(create_backend("reference", "cpu"), cornell_box(), config)
    rows = level_memory(host.tree, host.recoded, config)
    total = totals(rows)
    half, num = config.front_bins, host.tree.num_patches
    assert total.patches == num and total.bins == num * half
    assert total.received == np.unique(host.recoded.dst).size
    assert total.received <= total.pushed <= total.bins
    assert total.pulled == np.count_nonzero(host.tree.first_child >= 0) * half
    assert total.dense["incident"] == total.dense["exitant"] == num * half * VALUE_BYTES
    assert total.sparse["exitant"] == num * VALUE_BYTES
    if method == "iv":
        assert total.antiradiance_senders == 0
        assert total.sparse["replaced link"] == len(host.recoded.src) * 4
    else:
        assert 0 < total.antiradiance_senders < total.bins
    megabytes = light_megabytes(host.tree, host.recoded, config)
    assert megabytes["dense"] == sum(total.dense.values()) / MIB
    assert 0 < megabytes["sparse"] < megabytes["dense"] / 2
