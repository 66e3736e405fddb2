"""Torch's fused bounce and light state: the bounce over two reused buffers, its CUDA graphs,
the light arrays a second frame reuses, and the bounce over a plan's slots on a moving scene."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from backends.torch import TorchBackend, fast, light
from framework.core.config import LinkConfig
from framework.core.stages import StageGroup
from framework.harness.measure.runs import light_run, link_creation
from tests.conftest import cornell_box


def test_the_fused_bounce_reuses_two_buffers():
    """Three fused AR bounces give the staged light, and gather writes into two alternating
    buffers (the Lin_prev a bounce reads is never the one it writes)."""
    backend = TorchBackend("cpu")
    config = LinkConfig(64, 1 / 64, "ar")
    staged = light_run(backend, cornell_box(), config, 3).field
    creation, _ = link_creation(backend, cornell_box(), config)
    scene, tree = creation.scene, creation.tree
    direct = backend.direct_light(scene, tree)
    state = backend.init_light(scene, tree, direct)
    bounce = backend.fused_paths[StageGroup.BOUNCE]
    written = []
    for _ in range(3):
        before = state.incident_prev.data_ptr()
        state = bounce(scene, tree, creation.recoded, state)
        assert state.incident.data_ptr() != before
        written.append(state.incident.data_ptr())
    assert written[0] == written[2] != written[1]
    got = backend.light_to_host(state, direct)
    for name in ("incident", "exitant"):
        np.testing.assert_allclose(getattr(got, name), getattr(staged, name), rtol=1e-6,
                                   atol=1e-9, err_msg=name)


def test_a_cuda_bounce_captures_a_set_of_buffers_met_twice_and_replays_it(monkeypatch):
    """The bookkeeping of the fused bounce on CUDA, with the capture and the stages counted
    instead of run: a set of buffers met once runs eagerly, met again it is captured and
    replayed, and after that only replayed."""
    import dataclasses

    calls = []

    class Graph:
        def replay(self):
            calls.append("replay")

    def bounce_into(scene, tree, recoded, state, out, slots):
        calls.append("eager")
        return state

    def capture(device, run, warm):
        calls.append("capture")
        return Graph(), run()

    from backends.torch import device_graphs as graphs

    monkeypatch.setattr(fast.light_bounce, "bounce_into", bounce_into)
    monkeypatch.setattr(graphs, "capture", capture)
    bounce = fast.FusedBounce()
    backend = TorchBackend("cpu")
    run = light_run(backend, cornell_box(), LinkConfig(16, 1 / 4, "iv"), 0)
    scene = dataclasses.replace(run.creation.scene, device=torch.device("cuda"))
    state = run.light.light
    for _ in range(3):
        bounce(scene, run.creation.tree, run.creation.recoded, state)
    assert calls == ["eager", "capture", "eager", "replay", "replay"]


@pytest.mark.parametrize("bounces", [2, 3])
def test_a_second_frame_on_the_same_tree_reuses_the_light_arrays(bounces):
    """init_light hands out the pooled arrays for the same compact tree (zeroed), and direct
    light its pooled E_direct, so the fused bounce meets the same buffers again: the light
    equals the first frame's, whatever the parity of the bounces (the buffer a bounce writes
    is never the Lin_prev it reads, though the pool brings the same buffers back)."""
    from framework.core.timing import StageTimer
    from framework.flow.transport import transport

    backend = TorchBackend("cpu")
    creation, _ = link_creation(backend, cornell_box(), LinkConfig(64, 1 / 16, "ar"), "fast")
    fields, states, directs = [], [], []
    for _ in range(2):
        run = transport(backend, creation.scene, creation.tree, creation.recoded, bounces,
                        StageTimer(backend.clock(), enabled=False), "fast")
        fields.append(backend.light_to_host(run.light, run.direct))
        states.append(run.light)
        directs.append(run.direct)
    assert np.array_equal(fields[0].exitant, fields[1].exitant)
    assert np.array_equal(fields[0].incident, fields[1].incident)
    assert directs[0] is directs[1]
    assert states[0].exitant is states[1].exitant
    assert states[0].hierarchy is states[1].hierarchy


def test_a_walk_with_new_level_sizes_is_not_refreshed_in_place():
    """A tree whose level sizes differ from the kept walk's gets a new walk (a CUDA graph keyed
    by the old one's tensors is then not replayed)."""
    backend = TorchBackend("cpu")
    pool = backend.light_states
    small, _ = link_creation(backend, cornell_box(), LinkConfig(16, 1 / 4, "ar"))
    kept = pool.walk(small.scene, small.tree)
    assert pool.walk(small.scene, small.tree) is kept
    moved = dataclasses.replace(small.tree, first_child=torch.full_like(small.tree.first_child, -1))
    fresh = pool.walk(small.scene, moved)
    assert fresh is not kept and fresh.children == ()


def _dynamic_frames(backend, frames: int, config: LinkConfig, bounces: int = 2):
    from framework.dynamic.frames import frame_camera, run_frames
    from framework.harness.sweep.animation_file import load_animated_scenario
    from tests.conftest import ROOT

    loaded = load_animated_scenario(ROOT / "scenarios" / "dynamic.yaml", frames=frames)
    scenario = dataclasses.replace(loaded, bounces=bounces, config=config,
                                   render=dataclasses.replace(loaded.render, width=16, height=12))
    return run_frames(backend, scenario, frames, frame_camera(scenario), "fast", warmup=1)


@pytest.mark.parametrize("method", ["ar", "iv"])
def test_a_bounce_over_the_plan_slots_gives_the_bounce_over_the_links(method):
    """The slotted bounce (CUDA's default: every slot of the plan, those past the count made
    harmless, light arrays and walk padded to their room) renders the frames of a moving scene
    as the bounce over the links alone does."""
    config = LinkConfig(16, 1 / 64, method)
    runs = []
    for slots in (True, False):
        backend = TorchBackend("cpu")
        backend.fused_paths[StageGroup.BOUNCE] = fast.FusedBounce(slots=slots)
        backend.light_states = light.StatePool(padded=slots)
        runs.append(_dynamic_frames(backend, 4, config))
    assert len({f.counts.num_patches for f in runs[0]}) > 1, "NP should vary over the frames"
    for slotted, exact in zip(*runs):
        assert slotted.counts == exact.counts
        np.testing.assert_allclose(slotted.pixels, exact.pixels, atol=1)


def test_the_frames_of_a_moving_scene_share_one_bounce_graph(monkeypatch):
    """After the first (staged) frame, the frames of the dynamic scene hand the slotted bounce
    the same tensors: the plan's scene and link slots, light arrays and walk with room for
    each frame's sizes (exact at first, grown once outgrown). So the key of each bounce of a
    frame changes once at most, then holds: on CUDA, its graph is replayed. (On the CPU a plan
    records its operations anew at each replay, so there its link slots keep their shapes but
    not their addresses; a CUDA graph's outputs keep both.)"""
    keys = []
    bounce_into = fast.light_bounce.bounce_into

    def recording(scene, tree, recoded, state, out, slots):
        device, links, arrays, method = fast.graph_key(scene, recoded, state, out, slots)
        shapes = tuple(None if t is None else t[1] for t in links)
        keys.append((device, shapes, links[:3], arrays, method))
        return bounce_into(scene, tree, recoded, state, out, slots)
    monkeypatch.setattr(fast.light_bounce, "bounce_into", recording)
    backend = TorchBackend("cpu")
    backend.fused_paths[StageGroup.BOUNCE] = fast.FusedBounce(slots=True)
    backend.light_states = light.StatePool(padded=True)  # CUDA's pool
    bounces, frames = 2, 6
    _dynamic_frames(backend, frames, LinkConfig(16, 1 / 64, "ar"), bounces)
    per_frame = [tuple(keys[i:i + bounces]) for i in range(0, len(keys), bounces)]
    planned = per_frame[1:]  # the warm-up frame ran the staged observation
    assert len(planned) == frames
    changes = sum(a != b for a, b in zip(planned, planned[1:]))
    assert changes <= 1 and len(set(planned[-3:])) == 1
