"""Torch's render graphs (``backends.torch.device_graphs``, ``render._on_device``): their bookkeeping,
with the capture counted instead of run (no GPU needed), and the key that the frames of a
moving scene give the render.

Skipped as a whole where torch is not installed.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from backends.torch import TorchBackend, fast, light, render
from backends.torch import device_graphs as graphs
from framework.core.config import LinkConfig
from framework.core.stages import RenderOptions, StageGroup
from framework.dynamic.frames import frame_camera, run_frames
from framework.harness.sweep.animation_file import load_animated_scenario
from framework.harness.measure.runs import light_run
from tests.conftest import ROOT, cornell_box


def _cuda_like_backend() -> TorchBackend:
    """A CPU backend with CUDA's slotted bounce and padded light pool."""
    backend = TorchBackend("cpu")
    backend.fused_paths[StageGroup.BOUNCE] = fast.FusedBounce(slots=True)
    backend.light_states = light.StatePool(padded=True)
    return backend


def test_a_cuda_render_captures_a_key_met_twice_and_replays_it(monkeypatch):
    """On CUDA a render met once runs eagerly; met again it is captured and replayed, then
    only replayed; the pixels are those of the eager render. (The device work runs on the
    CPU scene, the key is fixed: ``test_the_frames_of_a_moving_scene_share_one_render_key``.)"""
    calls = []

    class Graph:
        def replay(self):
            calls.append("replay")

    def capture(device, run, warm):
        calls.append("capture")
        return Graph(), run()

    backend = TorchBackend("cpu")
    run = light_run(backend, cornell_box(), LinkConfig(16, 1 / 4, "ar"), 1)
    image = render._image

    def counted(scene, *args):
        calls.append("eager")
        return image(run.creation.scene, *args)   # the CPU scene the "CUDA" one stands for

    monkeypatch.setattr(graphs, "capture", capture)
    monkeypatch.setattr(render, "_image", counted)
    monkeypatch.setattr(render, "render_key", lambda *args: "the same tensors")
    camera = dataclasses.replace(cornell_box().camera, width=8, height=6)
    shown = backend.render_display(run.creation.scene, run.creation.tree, run.light.light,
                                   camera, RenderOptions(), 1.0)
    calls.clear()
    scene = dataclasses.replace(run.creation.scene, device=torch.device("cuda"))
    pool = graphs.Graphs()
    for _ in range(3):
        got = render.render_display(pool, scene, run.creation.tree, run.light.light, camera,
                                    RenderOptions(), 1.0)
        assert np.array_equal(got, shown)
    assert calls == ["eager", "capture", "eager", "replay", "replay"]


def test_the_frames_of_a_moving_scene_share_one_render_key(monkeypatch):
    """After the first (staged) frame, the frames of the dynamic scene hand the render the same
    tensors (the pooled posed buffer, the plan's compact indices, the pooled Lout with room
    for each frame): its key changes once at most, then holds, so on CUDA one graph replays."""
    keys = []
    on_device = render._on_device

    def recording(pool, scene, tree, state, camera, options, exposure):
        keys.append(render.render_key(scene, tree, state, camera, options, exposure))
        return on_device(pool, scene, tree, state, camera, options, exposure)

    monkeypatch.setattr(render, "_on_device", recording)
    loaded = load_animated_scenario(ROOT / "scenarios" / "dynamic.yaml", frames=6)
    scenario = dataclasses.replace(loaded, bounces=2, config=LinkConfig(16, 1 / 64, "ar"),
                                   render=dataclasses.replace(loaded.render, width=16, height=12))
    frames = run_frames(_cuda_like_backend(), scenario, 6, frame_camera(scenario), "fast",
                        warmup=1)
    assert len({f.counts.num_patches for f in frames}) > 1, "NP should vary over the frames"
    planned = keys[1:]  # the warm-up frame ran the staged observation
    changes = sum(a != b for a, b in zip(planned, planned[1:]))
    assert changes <= 1 and len(set(planned[-3:])) == 1


def test_direct_and_initial_light_replay_their_graphs_over_a_moving_scene(monkeypatch):
    """On CUDA, direct light and initial light replay graphs keyed by the tensors they read
    (``light_direct.direct_key``, ``light.init_key``): over the frames of the moving scene in
    fast mode the keys come back and the graphs replay. (The capture is counted, not run; the
    card's ``test_dynamic_conformance`` checks the replayed frames' pixels.)"""
    from backends.torch import light, light_direct
    from framework.core.geometry import SceneGeometry
    from framework.flow.pipeline import create_links, untimed

    class Graph:
        def replay(self):
            pass

    monkeypatch.setattr(graphs, "capture", lambda device, run, warm: (Graph(), run()))
    monkeypatch.setattr(graphs, "captures_on", lambda device: True)
    scenario = load_animated_scenario(ROOT / "scenarios" / "dynamic.yaml", frames=6)
    config = LinkConfig(16, 1 / 64, "ar")
    backend = _cuda_like_backend()
    pool = backend.light_states
    for t in (0.0, 0.0, 0.5, 1.0, 1.5, 2.0, 2.5, 0.25, 0.75):
        geometry = SceneGeometry.build(scenario.animation.frame(t), config)
        creation = create_links(backend, geometry, untimed(backend), "fast")
        scene, tree = creation.scene, creation.tree
        light.init_light(pool, scene, tree, light_direct.direct_light(pool, scene, tree))
        del creation, scene, tree  # as a frame frees its scene: its buffers come back
    uses = pool.graphs.uses
    counts = (uses.direct, uses.captured, uses.replayed)
    assert uses.direct <= 6 and uses.captured <= 4 and uses.replayed >= 8, counts
