"""Frames replayed as one graph (``framework.flow.frame_graph``): the capture rules on a toy
device, the choice of frame graphs, and Warp's frame graphs on CUDA against its frames run
stage by stage (pixels and counts equal), an overflowing replay included.

The Warp tests need a CUDA device (Warp has no graphs on the CPU) and are skipped without one.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from framework.core.config import LinkConfig
from framework.core.errors import ConfigError
from framework.core.registry import create_backend
from framework.dynamic.frames import frame_camera, frame_graphs
from framework.flow import frame_graph
from framework.flow.frame_graph import FrameGraphs
from framework.flow.lru_cache import Recent
from framework.harness.sweep.animation_file import load_animated_scenario
from tests.conftest import ROOT

CONFIG = LinkConfig(16, 1 / 64, "ar")


class Toy:
    """A device whose work is a list of operations: run at once, or recorded by a capture and
    run at each launch."""

    def __init__(self):
        self.recording: list | None = None
        self.finished = 0

    def op(self, fn) -> None:
        if self.recording is not None:
            self.recording.append(fn)
        else:
            fn()

    def capture(self, issue) -> list:
        self.recording = []
        try:  # a capture ends however its work ends (as wp.ScopedCapture does)
            issue()
            return self.recording
        finally:
            self.recording = None

    def launch(self, graph: list) -> None:
        for fn in graph:
            fn()

    def wait(self) -> None:
        self.finished += 1

    def graphs(self) -> FrameGraphs:
        return FrameGraphs(self.capture, self.launch, self.wait)


def _toy_frame(toy: Toy, staging: list, out: list, value: int, extra: str = ""):
    """A frame posed from ``value`` through ``staging`` (pinned memory): the host writes it (or
    registers its writer under capture), the device doubles it into ``out``."""
    def issue():
        frame_graph.note(("poses", id(staging)), staging)
        if frame_graph.inlined():
            frame_graph.host_input(lambda v: staging.__setitem__(0, v))
        else:
            staging[0] = value
        frame_graph.note(("work", extra))
        toy.op(lambda: out.append(2 * staging[0]))
        return "result"
    return issue


def test_a_key_runs_directly_then_is_captured_and_replays_with_each_frames_inputs():
    toy, staging, out = Toy(), [0], []
    graphs = toy.graphs()
    for value in (1, 2, 3, 4):
        assert graphs.run("k", _toy_frame(toy, staging, out, value), value) == "result"
    assert out == [2, 4, 6, 8]
    assert (graphs.direct, graphs.captured, graphs.replayed) == (1, 1, 3)
    assert toy.finished == 3 and len(graphs) == 1 and graphs.refused == {}


def test_a_capture_whose_trace_differs_from_the_run_before_runs_directly():
    toy, staging, out = Toy(), [0], []
    graphs = toy.graphs()
    for value in (1, 2, 3):
        graphs.run("k", _toy_frame(toy, staging, out, value, extra=str(value)), value)
    assert out == [2, 4, 6]
    assert graphs.refused == {"k": "differs"} and len(graphs) == 0
    assert graphs.replayed == 0 and graphs.direct == 3


def test_a_refused_run_is_not_captured_after_and_the_next_runs_are():
    toy, staging, out = Toy(), [0], []
    graphs = toy.graphs()

    def refusing(value):
        issue = _toy_frame(toy, staging, out, value)

        def run():
            frame_graph.refuse("reads the device")
            return issue()
        return run

    graphs.run("k", refusing(1), 1)
    assert graphs.refused == {"k": "reads the device"}
    for value in (2, 3, 4):
        graphs.run("k", _toy_frame(toy, staging, out, value), value)
    assert out == [2, 4, 6, 8] and (graphs.direct, graphs.captured, graphs.replayed) == (2, 1, 2)
    graphs.forget("k")
    graphs.run("k", _toy_frame(toy, staging, out, 5), 5)
    assert out[-1] == 10 and graphs.direct == 3 and len(graphs) == 0


def test_a_capture_that_would_make_a_device_object_stops_and_the_frame_runs_directly():
    """A cache miss under capture (the previous frame's slot still held elsewhere) raises
    CaptureRefused before anything is made; the frame runs directly, the cache holds only what
    direct runs made, and the outputs are right."""
    toy, staging, out = Toy(), [0], []
    graphs, slots = toy.graphs(), Recent(8)

    def frame(value):
        issue = _toy_frame(toy, staging, out, value)

        def run():
            slots.take(value, lambda: f"slot {value}")  # each frame a new slot
            return issue()
        return run

    for value in (1, 2, 3):
        graphs.run("k", frame(value), value)
    assert out == [2, 4, 6] and graphs.direct == 3 and len(graphs) == 0
    assert "would make a new value of a cache" in graphs.refused["k"]
    assert sorted(slots.items) == [1, 2, 3]
    with pytest.raises(frame_graph.CaptureRefused, match="would make a new upload slot"):
        with frame_graph.tracing(frame_graph.Trace(inline=True)):
            frame_graph.creating("a new upload slot")


def test_outside_a_frame_the_capture_points_note_nothing():
    assert frame_graph.current() is None and not frame_graph.inlined()
    frame_graph.note("k", object())
    frame_graph.refuse("nothing to refuse")
    frame_graph.host_input(lambda inputs: None)
    frame_graph.creating("anything")


def test_frame_graphs_are_chosen_only_where_every_condition_holds():
    reference = create_backend("reference", "cpu")
    assert frame_graphs(reference, "fast") is None
    assert frame_graphs(reference, "fast", graph="off") is None
    with pytest.raises(ConfigError, match="frame_graph.*'sometimes'.*auto"):
        frame_graphs(reference, "fast", graph="sometimes")
    with pytest.raises(ConfigError, match="frame_graph.*needs fast mode"):
        frame_graphs(reference, "staged", graph="on")
    with pytest.raises(ConfigError, match="frame_graph.*needs frames posed on the device"):
        frame_graphs(reference, "fast", graph="on")


def _warp_cuda() -> list[str]:
    try:
        from backends.warp import WarpBackend
    except ImportError:
        return []
    return [d.name for d in WarpBackend.devices() if d.name.startswith("cuda")]


CUDA = _warp_cuda()
needs_cuda = pytest.mark.skipif(not CUDA, reason="Warp with a CUDA device not available")


def test_warp_on_the_cpu_has_no_frame_graphs():
    warp = pytest.importorskip("backends.warp")
    backend = warp.WarpBackend("cpu")
    assert backend.frame_graphs() is None and frame_graphs(backend, "fast") is None
    with pytest.raises(ConfigError, match="needs frame graphs, which warp on cpu has not"):
        frame_graphs(backend, "fast", graph="on")


def _scenario(method: str, frames: int = 6):
    loaded = load_animated_scenario(ROOT / "scenarios" / "dynamic.yaml", frames=frames)
    return dataclasses.replace(loaded, bounces=2, config=dataclasses.replace(CONFIG, method=method),
                               render=dataclasses.replace(loaded.render, width=24, height=16))


def _same_frames(graphed, plain) -> None:
    for a, b in zip(graphed, plain, strict=True):
        assert (a.counts.num_patches, a.counts.num_links) == (b.counts.num_patches,
                                                              b.counts.num_links)
        np.testing.assert_array_equal(a.pixels, b.pixels)


@needs_cuda
@pytest.mark.parametrize("device", CUDA)
@pytest.mark.parametrize("method", ["ar", "iv"])
def test_warp_frames_replayed_as_one_graph_equal_the_frames_run_stage_by_stage(method, device):
    """Every timed frame after the warm-up's capture is one graph replay; its counts and pixels
    are those of the same frame run stage by stage (each stage its own graph)."""
    from backends.warp import WarpBackend
    from framework.dynamic.frames import run_frames

    scenario = _scenario(method)
    camera = frame_camera(scenario)
    backend = WarpBackend(device)
    graphed = run_frames(backend, scenario, 6, camera, "fast", warmup=2, frame_graph="on")
    graphs = backend.frame_graphs()
    assert graphs.captured >= 1 and graphs.replayed >= 4  # a regrown plan is captured anew
    assert all(np.isnan(f.phases["lc"]) and f.phases["device"] > 0 for f in graphed)
    plain = run_frames(WarpBackend(device), scenario, 6, camera, "fast", warmup=2,
                       frame_graph="off")
    _same_frames(graphed, plain)


@needs_cuda
@pytest.mark.parametrize("device", CUDA)
def test_warp_frame_graph_whose_replay_overflows_runs_the_frame_again(device):
    """A frame graph captured on a plan that a later frame outgrows: that frame's replay
    overflows, the graph is forgotten and the frame runs again on the regrown plan; its counts
    and pixels are those of the frame run stage by stage."""
    from backends.warp import WarpBackend
    from framework.core.geometry import SceneGeometry
    from framework.core.stages import StageGroup
    from framework.dynamic.frames import render_frame
    from framework.flow.schedule import frame_schedule

    scenario = _scenario("ar", frames=12)
    camera = frame_camera(scenario)
    staged = {float(t): render_frame(WarpBackend(device), scenario, float(t), camera, "staged")
              for t in scenario.animation.times(12)}
    first = min(staged)
    larger = [t for t, f in staged.items()
              if f.counts.num_patches > staged[first].counts.num_patches]
    if not larger:
        pytest.skip("no frame of the loop has more patches than its first")
    backend = WarpBackend(device)
    rest = SceneGeometry.build(scenario.scene, scenario.config)
    graphs = backend.frame_graphs()
    render_frame(backend, scenario, first, camera, "fast", rest=rest, graphs=graphs)  # plans
    path = backend.fused(StageGroup.LINK_CREATION)
    scene = backend.upload_posed(rest, scenario.animation.poses(first))
    key, plan = path.key(scene), path.cached(scene)
    exact = dataclasses.replace(plan.capacities, patches=staged[first].counts.num_patches)
    path.cache.put(key, path.build(scene, exact))
    del scene
    for _ in range(3):  # direct, captured, replayed: on the exact plan
        frame = render_frame(backend, scenario, first, camera, "fast", rest=rest, graphs=graphs)
    assert graphs.replayed == 2
    steps = tuple(step.label() for step in frame_schedule(scenario.bounces))
    assert frame.steps == steps, "a replayed frame lists the steps its graph was captured from"
    _same_frames([frame], [staged[first]])
    outgrown = render_frame(backend, scenario, larger[0], camera, "fast", rest=rest,
                            graphs=graphs)
    assert len(graphs) == 0, "the overflowing replay should forget its graph"
    assert outgrown.steps == steps + steps[2:-1], "settle runs the work again on a regrown plan"
    _same_frames([outgrown], [staged[larger[0]]])
