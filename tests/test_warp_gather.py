"""The Warp backend's two forms of an AR bounce's gather over a planned link creation's links
(``LINKBENCH_WARP_GATHER``): atomic adds into each receiver bin, or ``segmented``, where the
plan recodes the links into their receiver bins' slots and one thread sums each bin. On every
Warp device present: the links equal the staged ones (as sets), each bin's slots hold its own
links, and three fused bounces give the staged light.
"""

from __future__ import annotations

import contextlib
import os

import numpy as np
import pytest

wp = pytest.importorskip("warp")

from backends.warp import WarpBackend
from backends.warp.fast_plan import GATHER, gather_form
from framework.core.config import LinkConfig
from framework.core.errors import ConfigError
from framework.core.randomscene import random_scene
from framework.core.stages import StageGroup
from framework.harness.gate.conformance import Comparison, compare_light, compare_link_creation
from framework.harness.measure.runs import light_run, link_creation
from tests.conftest import cornell_box
from tests.devices import usable

DEVICES = usable(WarpBackend)
CASES = [("box", LinkConfig(64, 1 / 64, "ar")), ("box", LinkConfig(16, 1 / 16, "ar", push_down=1)),
         (7, LinkConfig(64, 1 / 64, "ar"))]
BOUNCES = 3


@contextlib.contextmanager
def gather(form: str):
    """``LINKBENCH_WARP_GATHER`` set to ``form`` inside, restored after."""
    outer = os.environ.get(GATHER.variable)
    os.environ[GATHER.variable] = form
    try:
        yield
    finally:
        if outer is None:
            del os.environ[GATHER.variable]
        else:
            os.environ[GATHER.variable] = outer


def _scene(key):
    return cornell_box() if key == "box" else random_scene(key, 10)


def _bins_hold_their_links(recoded) -> None:
    """Slots [ends[i-1], ends[i]) hold exactly the links of receiver bin i."""
    n = recoded.length()
    ends = recoded.ends.numpy()
    dst = recoded.dst.numpy()[:n]
    begins = np.concatenate([[0], ends[:-1]])
    assert ends[-1] == n and np.all(begins <= ends)
    owner = np.repeat(np.arange(ends.shape[0]), ends - begins)
    np.testing.assert_array_equal(dst, owner)


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("key, config", CASES, ids=[f"{k}-{c.label().replace(' ', '_')}"
                                                    for k, c in CASES])
def test_the_segmented_gather_gives_the_staged_links_and_light(device, key, config):
    scene = _scene(key)
    staged_backend = WarpBackend(device)
    _, staged = link_creation(staged_backend, scene, config, "staged")
    want = light_run(staged_backend, scene, config, BOUNCES).field
    with gather("segmented"):
        backend = WarpBackend(device)
        assert gather_form(device) == "segmented"
        link_creation(backend, scene, config, "fast")   # the staged run that plans
        creation, fast = link_creation(backend, scene, config, "fast")
        assert backend.fused(StageGroup.LINK_CREATION).replays == 1
        result = compare_link_creation(fast, staged)
        assert result.ok and result.mismatched_links == 0, str(result)
        _bins_hold_their_links(creation.recoded)
        bounce = backend.fused(StageGroup.BOUNCE)
        direct = backend.direct_light(creation.scene, creation.tree)
        state = backend.init_light(creation.scene, creation.tree, direct)
        for _ in range(BOUNCES):
            state = bounce(creation.scene, creation.tree, creation.recoded, state)
        got = backend.light_to_host(state, direct)
    checked = Comparison()
    compare_light(got, want, checked)
    assert checked.ok, str(checked)


def test_the_gather_form_is_chosen_per_device_kind_and_checked(monkeypatch):
    monkeypatch.delenv(GATHER.variable, raising=False)
    assert gather_form("cpu") == GATHER.defaults["cpu"] == "atomic"
    monkeypatch.setenv(GATHER.variable, "sorted")
    with pytest.raises(ConfigError, match="LINKBENCH_WARP_GATHER: got 'sorted'"):
        gather_form("cpu")
