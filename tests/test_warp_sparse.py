"""Warp's sparse light layout, resolved on the device, is the framework's host layout
(``framework.flow.sparse_layout``): the same bins and slots, the relay as a set, IV's rule."""

from __future__ import annotations

import numpy as np
import pytest

wp = pytest.importorskip("warp")

from backends.warp import light_sparse
from framework.core.config import LinkConfig
from framework.core.randomscene import random_scene
from framework.core.registry import create_backend
from framework.flow.sparse_layout import sparse_layout
from framework.harness.measure.runs import link_creation
from tests.conftest import cornell_box

CASES = [("box", LinkConfig(64, 1 / 64, "ar", storage="sparse")),
         ("3", LinkConfig(16, 1 / 64, "ar", push_down=1, storage="sparse")),
         ("box", LinkConfig(64, 1 / 64, "iv", storage="sparse")),
         ("3", LinkConfig(16, 1 / 64, "iv", push_down=2, storage="sparse"))]


def _triples(received, senders, rr, rs, factor) -> set:
    return set(zip(received[rr].tolist(), senders[rs].tolist(), np.round(factor, 7).tolist()))


@pytest.mark.parametrize("scene_key, config", CASES)
def test_the_device_layout_is_the_host_layout(scene_key, config):
    scene = cornell_box() if scene_key == "box" else random_scene(int(scene_key))
    creation, host = link_creation(create_backend("warp", "cpu"), scene, config)
    half, links = config.front_bins, creation.recoded.length()
    want = sparse_layout(host.tree, host.recoded, half, config.method)
    if config.method == "iv":
        levels = int(host.tree.level.max()) + 1
        got = light_sparse._iv_replaced(creation.scene, creation.tree, creation.recoded, links,
                                        half, levels)
        assert np.array_equal(got.numpy(), want.replaced)
        return
    got = {k: v.numpy() for k, v in light_sparse._ar_layout_device(
        creation.scene, creation.tree, creation.recoded, links, half).items()}
    for name in ("received", "link_received", "senders", "link_sender"):
        assert np.array_equal(got[name], getattr(want, name)), name
    assert got["relay_factor"].size == want.relay_factor.size > 0
    assert _triples(got["received"], got["senders"], got["relay_received"],
                    got["relay_sender"], got["relay_factor"]) == _triples(
        want.received, want.senders, want.relay_received, want.relay_sender, want.relay_factor)
