"""Warp backend specifics: the fused fast paths (on every Warp device present, the CPU too),
capacity overflow handling, plan reuse for a moved scene, and the IV tie rule."""

from __future__ import annotations

import dataclasses
import functools

import numpy as np
import pytest

wp = pytest.importorskip("warp")

from backends.warp import WarpBackend
from backends.warp.fast import plan_key
from backends.warp.fast_creation import WarpLinkCreation
from backends.warp.fast_plan import WarpRefinement
from backends.warp.reduce import mark_longer_links, write_minimum
from backends.warp.scene import WarpRecoded
from framework.core.config import LinkConfig
from framework.core.geometry import SceneGeometry
from framework.core.scene import Scene
from framework.core.stages import StageGroup
from framework.flow.capacity import SLACK, CapacityPlan, round_capacities
from framework.flow.schedule import link_creation_build, refinement_build
from framework.harness.gate.conformance import compare_link_creation
from framework.harness.measure.runs import link_creation
from tests.conftest import cornell_box
from tests.devices import usable

DEVICES = usable(WarpBackend)
CONFIGS = [LinkConfig(64, 1 / 16, "ar"), LinkConfig(64, 1 / 64, "iv", push_down=1)]


def _compare(backend: WarpBackend, scene: Scene, config: LinkConfig) -> None:
    """The fast path gives exactly the staged result (the same kernels run in both)."""
    _, staged = link_creation(backend, scene, config, "staged")
    _, fast = link_creation(backend, scene, config, "fast")
    result = compare_link_creation(fast, staged)
    assert result.ok and result.mismatched_links == 0, str(result)


def _links_of(backend: WarpBackend, geometry: SceneGeometry) -> set:
    links, rounds = backend.fused(StageGroup.LINK_REFINEMENT)(backend.upload(geometry))
    assert rounds > 1
    return backend.links_to_host(links).as_set()


def _staged_links(backend: WarpBackend, scene: Scene, config: LinkConfig) -> set:
    _, host = link_creation(backend, scene, config, "staged")
    return host.links.as_set()


@pytest.mark.parametrize("device", DEVICES)
def test_fused_refinement_replays_for_a_moved_scene(device):
    config = LinkConfig(64, 1 / 64, "ar")
    backend = WarpBackend(device)
    box = cornell_box()
    shift = np.array([0.0, 0.0, 0.0])
    moved_faces = []
    for face in box.faces:      # move the short block: same TREE layout, other links
        if face.name.startswith("short"):
            shift = np.array([-0.1, 0.0, 0.05])
        origin = tuple((np.asarray(face.origin) + shift).tolist())
        moved_faces.append(dataclasses.replace(face, origin=origin))
        shift = np.zeros(3)
    moved = dataclasses.replace(box, faces=tuple(moved_faces))
    first = _links_of(backend, SceneGeometry.build(box, config))
    second = _links_of(backend, SceneGeometry.build(moved, config))
    fused = backend.fused(StageGroup.LINK_REFINEMENT)
    assert (fused.rebuilds, fused.replays) == (1, 1)
    assert first == _staged_links(backend, box, config)
    assert second == _staged_links(backend, moved, config)
    assert first != second


@pytest.mark.parametrize("device", DEVICES)
def test_capacity_overflow_reruns_and_grows(device):
    config = LinkConfig(64, 1 / 64, "ar")
    backend = WarpBackend(device)
    geometry = SceneGeometry.build(cornell_box(), config)
    scene = backend.upload(geometry)
    fused = backend.fused(StageGroup.LINK_REFINEMENT)
    count = scene.num_faces * (scene.num_faces - 1)
    small = refinement_build(WarpRefinement)(
        scene, CapacityPlan(rounds=(count, SLACK, SLACK), links=SLACK))
    status = small.replay(scene)
    assert status.overflow
    fused.cache.put(plan_key(scene), small)
    links, _ = fused(scene)
    assert fused.rebuilds == 1 and fused.replays == 0
    assert backend.links_to_host(links).as_set() == _staged_links(backend, cornell_box(), config)
    links, _ = fused(scene)     # the rebuilt plan fits
    assert fused.replays == 1
    assert backend.links_to_host(links).as_set() == _staged_links(backend, cornell_box(), config)


def test_write_minimum_ties_go_to_the_smallest_sender():
    backend = WarpBackend("cpu")
    geometry = SceneGeometry.build(cornell_box(), LinkConfig(4, 1.0, "iv"))
    scene = backend.upload(geometry)
    tree = backend.compute_topology(scene, wp.ones(scene.tree_size, dtype=wp.int32))
    # Receiver bin 5: links from senders 7 and 3 at the same distance, 2 farther away;
    # receiver bin 6: a single link.
    dst = [5, 5, 5, 6]
    dist = [0.5, 0.5, 0.25 + 0.5, 0.1]
    sender = [7, 3, 2, 9]
    ints = lambda values: wp.array(values, dtype=wp.int32, device="cpu")
    floats = lambda values: wp.array(values, dtype=wp.float32, device="cpu")
    recoded = WarpRecoded(ints([0] * 4), ints(dst), ints([0] * 4), floats([1.0] * 4),
                          floats(dist), ints(sender), ints([4]), 4)
    keep = mark_longer_links(recoded, write_minimum(scene, tree, recoded)).numpy()
    assert keep.tolist() == [0, 1, 0, 1]


def test_warmup_loads_every_kernel_module_and_the_cpu_clock_is_the_host_s():
    from backends.warp.device import KERNEL_MODULES
    backend = WarpBackend("cpu")
    for name in KERNEL_MODULES:
        wp.get_module(name).unload()
    assert all(not wp.get_module(name).execs for name in KERNEL_MODULES)
    backend.warmup()
    assert all(wp.get_module(name).execs for name in KERNEL_MODULES)
    assert backend.clock().method == "host_perf_counter"
    assert backend.peak_memory_bytes() is None


@pytest.mark.parametrize("device", DEVICES)
def test_light_state_reused_for_the_same_tree(device):
    from framework.core.timing import StageTimer
    from framework.flow.transport import transport
    backend = WarpBackend(device)
    creation, _ = link_creation(backend, cornell_box(), LinkConfig(64, 1 / 16, "ar"), "fast")
    fields, states = [], []
    for _ in range(2):
        run = transport(backend, creation.scene, creation.tree, creation.recoded, 3,
                        StageTimer(backend.clock(), enabled=False), "fast")
        fields.append(backend.light_to_host(run.light, run.direct))
        states.append(run.light)
    # The AR gather adds with float atomics: on a GPU their order, and so the last bits of
    # the sums, differ from run to run; on the CPU they are exact.
    exact = not wp.get_device(device).is_cuda
    same = np.array_equal if exact else functools.partial(np.allclose, rtol=1e-5, atol=1e-7)
    assert same(fields[0].exitant, fields[1].exitant)
    assert np.array_equal(fields[0].direct, fields[1].direct)
    assert states[0] is states[1]       # the second frame reused the first one's arrays
    if wp.get_device(device).is_cuda:
        assert len(backend.fused(StageGroup.BOUNCE).graphs) == 1


def test_release_caches_drops_plans_and_graphs():
    backend = WarpBackend("cpu")
    link_creation(backend, cornell_box(), LinkConfig(64, 1 / 16, "ar"), "fast")
    assert backend.fused(StageGroup.LINK_CREATION).cache.plans
    backend.release_caches()
    assert not backend.fused(StageGroup.LINK_CREATION).cache.plans


@pytest.mark.parametrize("device", DEVICES)
def test_iv_reduction_overflow_reruns_exactly(device):
    """The reduced links get their own capacity (the kept count seen, grown); a frame keeping
    more overflows it, and the staged re-run gives the exact result."""
    config = LinkConfig(64, 1 / 16, "iv")
    backend = WarpBackend(device)
    _compare(backend, cornell_box(), config)            # discovery: the plan is sized
    fused = backend.fused(StageGroup.LINK_CREATION)
    key, plan = next(iter(fused.cache.plans.items()))
    lowering = plan.lowering
    assert lowering.recoded is None and lowering.reduced.capacity < lowering.links.capacity
    scene = backend.upload(SceneGeometry.build(cornell_box(), config))
    tiny = link_creation_build(WarpLinkCreation)(
        scene, dataclasses.replace(plan.capacities, kept=SLACK))
    assert tiny.replay(scene).overflow
    fused.cache.put(key, tiny)
    _compare(backend, cornell_box(), config)            # overflow: staged re-run, exact
    assert fused.rebuilds == 2


@pytest.mark.parametrize("form", ["one-pass", "three-pass"])
def test_planned_iv_recodes_only_the_kept_links(form, monkeypatch):
    """A planned IV link creation keeps no record of the links its reduction drops: after the
    refinement its plan holds the links' dst and sender bins, the minimum per bin and the list
    of the kept links (three-pass: and their flags), and its result equals the staged one."""
    monkeypatch.setenv("LINKBENCH_WARP_ROUNDS", form)
    backend = WarpBackend("cpu")
    _compare(backend, cornell_box(), LinkConfig(64, 1 / 16, "iv"))
    plan = next(iter(backend.fused(StageGroup.LINK_CREATION).cache.plans.values())).lowering
    names = {name for phase in plan.after_refinement() for name, _, _ in phase}
    flags = {"keep", "keep_offsets"}
    assert plan.recoded is None
    assert {"scratch", "scratch_offsets", "minimum", "kept_links"} <= names
    assert (flags <= names) == (form == "three-pass")
    assert plan.kept_links.shape[0] == plan.reduced.capacity


def test_the_heavy_kernels_carry_their_register_caps():
    from backends.warp import kernels
    from backends.warp.kernels import recode as kr
    from backends.warp.kernels import reduce as kv

    if not kernels.TAKES_REGISTER_CAPS:
        pytest.skip(f"Warp {wp.__version__} takes no cuda_max_registers")
    form_factor = [kr.recode_kernel, kr.bin_search_recode_kernel, kr.recode_at_slot_kernel,
                   kv.recode_kept_kernel]
    bin_search = [kr.bin_search_kernel, kr.bin_count_kernel, kv.bin_search_minimum_kernel]
    for group, cap in ((form_factor, kernels.FORM_FACTOR_REGISTERS),
                       (bin_search, kernels.BIN_SEARCH_REGISTERS)):
        for kernel in group:
            assert kernel.options.get("cuda_max_registers") == cap, kernel.key


def test_round_capacities_floor_the_small_last_rounds():
    caps = round_capacities([240, 1596, 35000, 1040, 68])
    floor = int(35000 * 0.1) + SLACK
    assert caps[0] == 240 and caps[2] == int(35000 * 1.5) + SLACK
    assert caps[3:] == (floor, floor, floor)        # two small rounds and one more
    assert max(caps[1:]) == caps[2]                  # no larger queue buffer than before


def test_refinement_plan_is_sized_from_the_staged_rounds():
    """The plan built on a first call launches each round at the capacity planned from the
    queue lengths of the staged run, on two queue buffers of the largest later round, and
    holds the grown count of final links."""
    from framework.flow.capacity import grow
    from framework.flow.pipeline import refine_links, untimed

    backend = WarpBackend("cpu")
    scene = backend.upload(SceneGeometry.build(cornell_box(), LinkConfig(64, 1 / 64, "ar")))
    lengths: list[int] = []
    links, rounds = refine_links(backend, scene, untimed(backend), lengths)
    fused = backend.fused(StageGroup.LINK_REFINEMENT)
    assert fused(scene)[1] == rounds
    plan = fused.cache.get(plan_key(scene)).lowering
    assert plan.capacities.rounds == round_capacities(lengths)
    pairs = scene.num_faces * (scene.num_faces - 1)
    assert lengths[0] == plan.initial.capacity == pairs and plan.capacities.chunks == ((0, pairs),)
    assert [q.capacity for q in plan.queues] == [max(plan.capacities.rounds[1:])] * 2
    assert plan.links.capacity == grow(backend.num_links(links))


def test_a_moving_scene_replays_the_plan_of_its_first_frame():
    """The dynamic box gains a ninth, larger tail of rounds at t = 1 s (the block nears a
    wall); the planned capacities absorb it without a rebuild."""
    from framework.harness.sweep.animation_file import load_animated_scenario

    scenario = load_animated_scenario("scenarios/dynamic.yaml")
    backend = WarpBackend("cpu")
    fused = backend.fused(StageGroup.LINK_CREATION)
    for t in (0.0, 1.0):
        geometry = SceneGeometry.build(scenario.animation.frame(t), scenario.config)
        _, host = link_creation(backend, geometry.scene, geometry.config, "fast")
        _, staged = link_creation(backend, geometry.scene, geometry.config, "staged")
        assert host.links.as_set() == staged.links.as_set()
    assert (fused.rebuilds, fused.replays) == (1, 1)


def test_the_frames_of_a_moving_scene_share_one_bounce_graph(monkeypatch):
    """After the first (staged) frame, the frames of the dynamic scene hand the fused bounce
    the same arrays and launch sizes: scene arrays refilled in place, the plan's tree and
    links, light states with room for each frame's NP (grown from the first), so the key holds:
    on CUDA, one captured graph for the whole animation."""
    from backends.warp import fast
    from framework.dynamic.frames import frame_camera, run_frames
    from framework.harness.sweep.animation_file import load_animated_scenario
    from tests.conftest import ROOT

    keys = []
    bounce = fast.FusedBounce.__call__

    def recording(self, scene, tree, recoded, state):
        keys.append(fast.graph_key(scene, tree, self.sized_by_capacity(recoded), state))
        return bounce(self, scene, tree, recoded, state)
    monkeypatch.setattr(fast.FusedBounce, "__call__", recording)
    loaded = load_animated_scenario(ROOT / "scenarios" / "dynamic.yaml", frames=5)
    scenario = dataclasses.replace(loaded, bounces=2, config=LinkConfig(16, 1 / 64, "ar"),
                                   render=dataclasses.replace(loaded.render, width=8, height=8))
    frames = run_frames(WarpBackend("cpu"), scenario, 5, frame_camera(scenario), "fast", warmup=1)
    assert len({f.counts.num_patches for f in frames}) > 1, "NP should vary over the frames"
    planned = keys[scenario.bounces:]  # the warm-up frame ran the staged observation
    assert len(planned) == 5 * scenario.bounces and len(set(planned)) == 1


def test_upload_refills_only_the_arrays_of_freed_scenes():
    from backends.warp.scene_upload import UploadPool, upload
    pool = UploadPool()
    config = LinkConfig(16, 1 / 16, "ar")
    geometry = SceneGeometry.build(cornell_box(), config)
    first = upload(geometry, "cpu", pool)
    pointers = {first.data.faces.ptr, first.albedo.ptr, first.lights.ptr}
    second = upload(geometry, "cpu", pool)
    assert not pointers & {second.data.faces.ptr, second.albedo.ptr, second.lights.ptr}
    del first
    box = cornell_box()
    recoloured = dataclasses.replace(box, faces=tuple(
        dataclasses.replace(face, albedo=(0.5, 0.25, 0.125)) for face in box.faces))
    moved = SceneGeometry.build(recoloured, config)
    third = upload(moved, "cpu", pool)
    assert {third.data.faces.ptr, third.albedo.ptr, third.lights.ptr} == pointers
    fresh = upload(moved, "cpu")
    for name in ("faces", "offset", "cosine_weight"):
        np.testing.assert_array_equal(getattr(third.data, name).numpy(),
                                      getattr(fresh.data, name).numpy())
    for name in ("albedo", "emission", "lights"):
        np.testing.assert_array_equal(getattr(third, name).numpy(), getattr(fresh, name).numpy())
    assert not np.array_equal(third.albedo.numpy(), second.albedo.numpy())
