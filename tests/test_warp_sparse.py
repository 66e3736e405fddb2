"""Warp's sparse light layout, resolved on the device, is the framework's host layout
(``framework.flow.sparse_layout``): the same bins and slots, the relay as a set, IV's rule; and
the fused sparse bounce (a CUDA graph's replay on a card) is its stages run one by one."""

from __future__ import annotations

import numpy as np
import pytest

wp = pytest.importorskip("warp")

from backends.warp import light_sparse_layout as warp_layout
from backends.warp import WarpBackend
from framework.core.config import LinkConfig
from framework.core.randomscene import random_scene
from framework.core.registry import create_backend
from framework.core.stages import StageGroup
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
    half = config.front_bins
    bins = creation.tree.slots() * half
    want = sparse_layout(host.tree, host.recoded, half, config.method)
    links = host.recoded.dst.size
    if config.method == "iv":
        got = warp_layout.iv_replaced(creation.scene, creation.tree, creation.recoded, bins)
        assert np.array_equal(got.numpy()[:links], want.replaced)
        return
    got = {k: v.numpy() for k, v in warp_layout.ar_layout(
        creation.scene, creation.tree, creation.recoded, bins).items()}
    for name in ("link_received", "link_sender"):
        got[name] = got[name][:links]
    for name in ("received", "link_received", "senders", "link_sender"):
        assert np.array_equal(got[name], getattr(want, name)), name
    assert got["relay_factor"].size == want.relay_factor.size > 0
    assert _triples(got["received"], got["senders"], got["relay_received"],
                    got["relay_sender"], got["relay_factor"]) == _triples(
        want.received, want.senders, want.relay_received, want.relay_sender, want.relay_factor)


def _cuda_devices() -> list[str]:
    return [d.name for d in WarpBackend.devices() if d.name.startswith("cuda")]


DEVICES = ["cpu", *(_cuda_devices() or [pytest.param(
    "cuda:0", marks=pytest.mark.skip(reason="Warp with a CUDA device not available"))])]


def _host_reads(monkeypatch) -> list[int]:
    """A one-element list counting ``wp.array.numpy`` calls from now on."""
    reads, numpy = [0], wp.array.numpy

    def counted(self, *args, **kwargs):
        reads[0] += 1
        return numpy(self, *args, **kwargs)

    monkeypatch.setattr(wp.array, "numpy", counted)
    return reads


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("method", ["ar", "iv"])
def test_the_fused_sparse_bounce_is_the_sparse_stages_run_one_by_one(device, method,
                                                                     monkeypatch):
    """Three fused bounces (on CUDA the second captured in a graph, the third replayed) give
    the light of three bounces run stage by stage; neither init_light nor a bounce after the
    first reads the host, and the layout is resolved once per state."""
    backend = create_backend("warp", device)
    config = LinkConfig(64, 1 / 64, method, storage="sparse")
    creation, _ = link_creation(backend, cornell_box(), config, "fast")
    scene, tree, recoded = creation.scene, creation.tree, creation.recoded
    direct = backend.direct_light(scene, tree)
    resolved = {"ar": "ar_layout", "iv": "iv_replaced"}[method]
    layouts, resolve = [0], getattr(warp_layout, resolved)
    monkeypatch.setattr(warp_layout, resolved,
                        lambda *a: (layouts.__setitem__(0, layouts[0] + 1), resolve(*a))[1])
    staged = backend.init_light(scene, tree, direct)
    for _ in range(3):
        for step in (lambda s: backend.gather(scene, recoded, s),
                     lambda s: backend.push(scene, tree, s),
                     lambda s: backend.local(scene, tree, s, direct),
                     lambda s: backend.pull(scene, tree, s)):
            staged = step(staged)
    fused = backend.fused(StageGroup.BOUNCE)
    reads = _host_reads(monkeypatch)
    light = backend.init_light(scene, tree, direct)
    assert reads[0] == 0
    light = fused(scene, tree, recoded, light)
    first = reads[0]
    for _ in range(2):
        light = fused(scene, tree, recoded, light)
    backend.synchronize()
    assert reads[0] == first and layouts[0] == 2
    assert first == (1 if method == "ar" else 0)
    want, got = staged.exitant.numpy(), light.exitant.numpy()
    np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-6 * np.abs(want).max())
