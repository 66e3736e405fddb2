"""Graph capture with the collector paused (``framework.flow.capture``): garbage of one library
collected in the middle of another's capture made Warp's capture fail on CUDA, after Torch's
CUDA graphs of earlier points became unreachable."""

from __future__ import annotations

import gc

import pytest

from framework.flow.capture import collector_paused


class _Cycle:
    """An object in a reference cycle (only the collector frees it) that says when it dies."""

    freed: list[str] = []

    def __init__(self, name: str):
        self.name, self.me = name, self

    def __del__(self):
        _Cycle.freed.append(self.name)


def test_no_garbage_is_collected_during_the_capture():
    _Cycle.freed.clear()
    with collector_paused():
        assert not gc.isenabled()
        _Cycle("during")
        for _ in range(3 * gc.get_threshold()[0]):  # enough allocations to trigger a collection
            [object()]
        assert "during" not in _Cycle.freed
    assert gc.isenabled()
    gc.collect()
    assert "during" in _Cycle.freed


def test_a_disabled_collector_stays_disabled():
    gc.disable()
    try:
        with collector_paused():
            pass
        assert not gc.isenabled()
    finally:
        gc.enable()


def test_warp_captures_after_torchs_graphs_became_garbage():
    torch = pytest.importorskip("torch", reason="torch is not installed")
    wp = pytest.importorskip("warp", reason="warp-lang is not installed")
    if not torch.cuda.is_available() or not wp.is_cuda_available():
        pytest.skip("no CUDA device for Torch and Warp")
    from backends.torch import TorchBackend
    from backends.warp import WarpBackend
    from framework.core.config import LinkConfig
    from framework.harness.measure.runs import light_run
    from tests.conftest import cornell_box

    config = LinkConfig(64, 1 / 64, "iv")
    torch_backend = TorchBackend("cuda:0")
    light_run(torch_backend, cornell_box(), config, 2, "fast")
    holder = _Cycle("torch graphs")
    holder.backend, torch_backend = torch_backend, None  # freed only by the collector
    del holder
    field = light_run(WarpBackend("cuda:0"), cornell_box(), config, 2, "fast").field
    assert field.exitant.size


def test_a_key_runs_directly_once_then_is_captured_and_replayed():
    from framework.flow.capture import SecondUse

    calls = []
    uses = SecondUse(kept=2, seen=8)

    def run(key):
        return uses.run(key, lambda: calls.append(("direct", key)) or "direct",
                        lambda: calls.append(("capture", key)) or f"graph {key}",
                        lambda graph: calls.append(("replay", graph)) or "replayed")

    assert [run("a"), run("a"), run("a")] == ["direct", "replayed", "replayed"]
    assert calls == [("direct", "a"), ("capture", "a"), ("replay", "graph a"),
                     ("replay", "graph a")]
    assert (uses.direct, uses.captured, uses.replayed) == (1, 1, 1)
    run("b"), run("b"), run("c"), run("c")     # b and c captured: a, least recent, dropped
    assert len(uses) == 2 and run("a") == "direct"


def test_a_key_may_run_directly_more_than_once_before_its_capture():
    from framework.flow.capture import SecondUse

    uses = SecondUse(direct_uses=2)
    got = [uses.run("k", lambda: "direct", lambda: "graph", lambda graph: graph)
           for _ in range(4)]
    assert got == ["direct", "direct", "graph", "graph"]
    assert (uses.direct, uses.captured, uses.replayed) == (2, 1, 1)
    with pytest.raises(ValueError, match="direct_uses"):
        SecondUse(direct_uses=0)
