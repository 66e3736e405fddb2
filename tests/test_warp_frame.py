"""The Warp backend's per-frame buffers: upload slots refilled in place for a moved scene (never
a live scene's), and the graphs of direct light, init light, bounce and render keyed by the
same arrays frame after frame (on CUDA: one capture each for a whole animation)."""

from __future__ import annotations

import dataclasses
import functools
from types import SimpleNamespace

import numpy as np
import pytest

wp = pytest.importorskip("warp")

from backends.warp import WarpBackend
from backends.warp.device_graphs import Graphs
from backends.warp.scene_upload import UploadPool, upload
from framework.core.config import LinkConfig
from framework.core.geometry import SceneGeometry
from framework.core.stages import StageGroup
from framework.dynamic.frames import frame_camera, run_frames
from framework.harness.sweep.animation_file import load_animated_scenario
from tests.conftest import ROOT
from tests.devices import usable

DEVICES = usable(WarpBackend)
CONFIG = LinkConfig(16, 1 / 64, "ar")


def _scenario(frames: int, bounces: int = 2):
    loaded = load_animated_scenario(ROOT / "scenarios" / "dynamic.yaml", frames=frames)
    return dataclasses.replace(loaded, bounces=bounces, config=CONFIG,
                               render=dataclasses.replace(loaded.render, width=8, height=8))


def _posed(t: float) -> SceneGeometry:
    scenario = _scenario(4)
    return SceneGeometry.build(scenario.animation.frame(t), scenario.config)


def _assert_uploaded(scene, geometry: SceneGeometry) -> None:
    """Every array of ``scene`` holds ``geometry``'s values, as the kernels read them."""
    faces, records = geometry.faces, scene.data.faces.numpy()
    for name in ("origin", "u", "v", "normal", "tangent", "bitangent"):
        np.testing.assert_array_equal(records[name], getattr(faces, name).astype(np.float32))
        np.testing.assert_array_equal(records[name + "64"], getattr(faces, name))
    for name in ("area", "box_min", "box_max"):
        np.testing.assert_array_equal(records[name], getattr(faces, name).astype(np.float32))
    np.testing.assert_array_equal(records["levels"], geometry.tree.levels)
    np.testing.assert_array_equal(scene.data.offset.numpy(), geometry.tree.offset)
    np.testing.assert_array_equal(scene.data.cosine_weight.numpy(),
                                  geometry.bins.cosine_weight.astype(np.float32))
    np.testing.assert_array_equal(scene.albedo.numpy(), faces.albedo.astype(np.float32))
    np.testing.assert_array_equal(scene.emission.numpy(), faces.emission.astype(np.float32))
    lights = scene.lights.numpy()
    for name in ("origin", "u", "v", "normal", "area"):
        np.testing.assert_array_equal(lights[name], getattr(geometry.lights, name))
    np.testing.assert_array_equal(lights["radiance"],
                                  geometry.lights.radiance.astype(np.float32))
    assert scene.data.num_faces == faces.count and scene.data.half == geometry.config.front_bins


def _pointers(scene) -> tuple:
    return (scene.data.faces.ptr, scene.data.offset.ptr, scene.data.cosine_weight.ptr,
            scene.albedo.ptr, scene.emission.ptr, scene.lights.ptr)


@pytest.mark.parametrize("device", DEVICES)
def test_a_moved_scene_refills_its_layout_s_slot_and_a_live_one_keeps_its_own(device):
    pool = UploadPool()
    rest, moved, later = _posed(0.0), _posed(1.0), _posed(2.0)
    assert not np.array_equal(rest.faces.origin, moved.faces.origin)
    first = upload(rest, device, pool)
    pointers = _pointers(first)
    live = upload(moved, device, pool)              # the first scene is live: a new slot
    assert not set(pointers) & set(_pointers(live))
    _assert_uploaded(first, rest)
    _assert_uploaded(live, moved)
    del first
    again = upload(later, device, pool)             # the freed scene's slot, refilled
    assert _pointers(again) == pointers
    _assert_uploaded(again, later)
    _assert_uploaded(live, moved)


def test_a_slot_serves_one_layout():
    pool = UploadPool()
    coarse = _posed(0.0)
    fine = SceneGeometry.build(coarse.scene, LinkConfig(64, 1 / 256, "iv"))
    freed = upload(coarse, "cpu", pool)
    pointers = _pointers(freed)
    del freed
    other = upload(fine, "cpu", pool)              # another TREE layout and bin table
    assert not set(pointers) & set(_pointers(other))
    _assert_uploaded(other, fine)


@pytest.mark.parametrize("device", DEVICES)
def test_the_frames_of_a_moving_scene_replay_one_graph_per_stage(device, monkeypatch):
    """After the warm-up frame (the staged observation, on its own tree and link arrays) every
    frame gives direct light, init light and the render the same keys, so on CUDA each is
    captured once (the bounce's keys, sized by the links' capacity on CUDA only, are checked in
    test_warp_backend)."""
    keys: list[tuple] = []
    run = Graphs.run

    def recording(self, on, key, issue):
        keys.append(key)
        return run(self, on, key, issue)
    monkeypatch.setattr(Graphs, "run", recording)
    scenario = _scenario(5)
    backend = WarpBackend(device)
    frames = run_frames(backend, scenario, 5, frame_camera(scenario), "fast", warmup=1,
                        frame_graph="off")  # each stage its own graph (test_frame_graphs: one)
    assert len({f.counts.num_patches for f in frames}) > 1, "NP should vary over the frames"
    per_frame = 3 + scenario.bounces
    timed = keys[per_frame:]
    assert len(timed) == 5 * per_frame
    by_stage: dict[str, set] = {}
    for key in timed:
        by_stage.setdefault(key[0], set()).add(key)
    assert sorted(by_stage) == ["bounce", "direct", "init", "render"]
    assert [len(by_stage[stage]) for stage in ("direct", "init", "render")] == [1, 1, 1]
    if wp.get_device(device).is_cuda:
        captured = (len(backend._light_states.graphs) + len(backend._canvases.graphs)
                    + len(backend.fused(StageGroup.BOUNCE).graphs))
        assert captured == len({key for key in keys if keys.count(key) > 1})


def test_graphs_capture_a_key_on_its_second_use_and_replay_it_after(monkeypatch):
    """A fake CUDA device: the first use of a key issues its launches directly, the second
    captures and replays them, later ones replay; the CPU always issues directly."""
    from backends.warp import device_graphs as graphs

    events: list[str] = []

    class Capture:
        def __init__(self, device):
            self.graph = f"graph {len(events)}"

        def __enter__(self):
            events.append("capture")
            return self

        def __exit__(self, *exc):
            return False

    fake = SimpleNamespace(get_device=lambda name: SimpleNamespace(is_cuda=name == "cuda:0"),
                           ScopedCapture=Capture,
                           capture_launch=lambda graph: events.append(f"replay {graph}"))
    monkeypatch.setattr(graphs, "wp", fake)
    cache = graphs.Graphs(2)
    issue = functools.partial(events.append, "issue")
    for _ in range(3):
        cache.run("cuda:0", "a", issue)
    assert events == ["issue", "capture", "issue", "replay graph 1", "replay graph 1"]
    events.clear()
    for _ in range(3):
        cache.run("cpu", "b", issue)
    assert events == ["issue"] * 3 and len(cache) == 1


def test_render_display_returns_pixels_of_their_own():
    scenario = _scenario(3, bounces=1)
    frames = run_frames(WarpBackend("cpu"), scenario, 3, frame_camera(scenario), "fast",
                        warmup=0)
    pixels = [f.pixels for f in frames]
    assert not any(np.shares_memory(a, b) for a, b in zip(pixels, pixels[1:]))
    assert not np.array_equal(pixels[0], pixels[1])


@pytest.mark.skipif(not DEVICES, reason="Warp has no device")
def test_a_tree_at_a_freed_address_of_another_layout_gets_its_own_state():
    """The light-state pool's level bounds come from the TREE layout: a tree of another layout
    whose arrays land at a freed tree's address must not be handed the old layout's state."""
    from backends.warp.light import StatePool

    backend = WarpBackend(DEVICES[0])
    scenario = _scenario(4)
    coarse, fine = (backend.upload(SceneGeometry.build(scenario.animation.frame(0.0), config))
                    for config in (CONFIG, dataclasses.replace(CONFIG, a_min=1 / 256)))
    tree = SimpleNamespace(key=SimpleNamespace(ptr=4096), slots=lambda: 10)
    pool = StatePool()
    assert pool._capacity(coarse, tree)[0] != pool._capacity(fine, tree)[0]
