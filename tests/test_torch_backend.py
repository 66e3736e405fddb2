"""Torch-specific checks beyond the conformance matrix: the float32 form factor where Lambert's
sum cancels, the IV ordering key, device validation, the CPU thread policy, a scene without
lights, and the planned fast paths on the CPU (replay, overflow and rebuild, uploads of a
moving scene); the fused bounce and light state are ``tests/test_torch_bounce.py``'s.

Skipped as a whole where torch is not installed.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from backends.reference.patch import form_factor as reference_form_factor
from backends.torch import TorchBackend, fast
from backends.torch import device as devices
from backends.torch.patch import form_factor
from backends.torch.reduce import order_key
from backends.torch.scene import Recoded
from framework.core.config import LinkConfig
from framework.core.errors import BackendUnavailableError
from framework.core.geometry import SceneGeometry
from framework.core.outputs import RecodedLinks
from framework.core.randomscene import random_scene
from framework.core.stages import StageGroup
from framework.flow.pipeline import select_fused
from framework.harness.gate.conformance import HostLinkCreation
from framework.harness.measure.runs import light_run, link_creation
from tests.conftest import cornell_box

CORNER_U = np.array([-1.0, 1.0, 1.0, -1.0])
CORNER_V = np.array([-1.0, -1.0, 1.0, 1.0])


def _dyadic(rng: np.random.Generator, shape: tuple[int, ...], scale: float) -> np.ndarray:
    """Random values on a 2^-12 grid, exact in float32, so both sides see the same geometry."""
    return np.round(rng.uniform(-scale, scale, shape) * 4096.0) / 4096.0


def _grazing_quads(count: int, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Sender quads (centre d, half sides du, dv; (count, 3) each, receiver at the origin with
    normal z) that reach just above the receiver's horizon: one corner or edge at heights of
    0 to 2^-10 m, the rest below."""
    rng = np.random.default_rng(seed)
    d = _dyadic(rng, (count, 3), 0.5)
    du = _dyadic(rng, (count, 3), 0.05)
    dv = _dyadic(rng, (count, 3), 0.05)
    corner_z = d[:, 2:3] + CORNER_U * du[:, 2:3] + CORNER_V * dv[:, 2:3]
    lift = np.round(rng.uniform(0.0, 1.0, (count, 1)) * 4.0) / 4096.0
    d[:, 2] += (lift - corner_z.max(axis=1, keepdims=True))[:, 0]
    return d, du, dv


def test_form_factor_keeps_precision_at_the_horizon():
    d, du, dv = _grazing_quads(4000, seed=7)
    corners = (d[:, None] + CORNER_U[None, :, None] * du[:, None]
               + CORNER_V[None, :, None] * dv[:, None])
    origin = np.zeros_like(d)
    normal = np.tile([0.0, 0.0, 1.0], (d.shape[0], 1))
    want = reference_form_factor(corners, origin, normal)
    def as_vec(x):
        return tuple(torch.tensor(x[:, k], dtype=torch.float32) for k in range(3))
    got = form_factor(as_vec(d), as_vec(du), as_vec(dv)).double().numpy()
    assert np.count_nonzero(want) > 1000
    np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-10)  # float32 near 0


def test_order_key_orders_by_distance_then_sender():
    dist2 = torch.tensor([0.25, 0.25, 1e-6, 4.0, 0.0], dtype=torch.float32)
    sender = torch.tensor([7, 3, 9, 1, 5], dtype=torch.int64)
    empty = torch.zeros(5)
    recoded = Recoded(src=sender, dst=sender, kind=sender.to(torch.int8), weight=empty,
                      dist=dist2.sqrt(), dist2=dist2, sender=sender)
    order = torch.argsort(order_key(recoded)).tolist()
    assert order == [4, 2, 1, 0, 3]


def test_absent_device_is_an_error_naming_the_present_ones():
    with pytest.raises(BackendUnavailableError, match="present: \\['cpu'"):
        TorchBackend("cuda:99")


def test_capabilities_declare_the_planned_paths_and_one_cpu_thread():
    """Every device declares the planned paths (the CPU runs what CUDA captures), and a CPU
    backend runs torch on one intra-op thread."""
    threads = torch.get_num_threads()
    try:
        torch.set_num_threads(2)
        backend = TorchBackend("cpu")
        assert torch.get_num_threads() == devices.CPU_THREADS
    finally:
        torch.set_num_threads(threads)
    caps = backend.capabilities
    assert caps.float64 is False and caps.atomics is True and caps.fused == fast.FUSED
    for group in StageGroup:
        assert select_fused(backend, "fast", group) is backend.fused_paths[group]


def test_scene_without_lights_has_no_direct_light():
    backend = TorchBackend("cpu")
    run = light_run(backend, random_scene(4, with_light=False), LinkConfig(16, 1 / 16, "ar"), 1)
    assert run.field.direct.shape[0] == run.host.tree.num_patches
    assert not np.any(run.field.direct)
    assert not np.any(run.field.exitant)


def _sorted_recoded(recoded: RecodedLinks) -> np.ndarray:
    """The recoded links as (NL, 5) float64 rows in lexicographic order."""
    rows = np.stack([recoded.src, recoded.dst, recoded.kind, recoded.weight, recoded.dist], 1)
    return rows[np.lexsort(rows.T[::-1])]


def _assert_same_link_creation(got: HostLinkCreation, want: HostLinkCreation) -> None:
    assert got.links.as_set() == want.links.as_set()
    assert len(got.links) == len(want.links)
    for name in ("key", "level", "parent", "first_child"):
        np.testing.assert_array_equal(getattr(got.tree, name), getattr(want.tree, name), name)
    np.testing.assert_array_equal(_sorted_recoded(got.recoded), _sorted_recoded(want.recoded))


def _host(backend: TorchBackend, links, tree, recoded) -> HostLinkCreation:
    return HostLinkCreation(backend.links_to_host(links), backend.tree_to_host(tree),
                            backend.recoded_to_host(recoded))


@pytest.mark.parametrize("config", [LinkConfig(64, 1 / 64, "iv"), LinkConfig(64, 1 / 16, "ar", 1)],
                         ids=["iv", "ar-push-down"])
def test_planned_link_creation_replays_the_staged_result(config):
    """The first call observes the staged flow and plans; the second replays the plan (counts
    on the device, one status read) and gives exactly the staged links, tree and recoded
    links, with the staged counts in its status."""
    backend = TorchBackend("cpu")
    staged_run, staged = link_creation(backend, cornell_box(), config)
    scene = backend.upload(SceneGeometry.build(cornell_box(), config))
    path = backend.fused_paths[StageGroup.LINK_CREATION]
    path(scene)
    links, tree, recoded, rounds = path(scene)
    assert (path.rebuilds, path.replays) == (1, 1)
    _assert_same_link_creation(_host(backend, links, tree, recoded), staged)
    counts = staged_run.counts
    assert rounds == counts.rounds and tree.num_patches == counts.num_patches
    plan = next(iter(path.cache.plans.values()))
    assert len(plan.capacities.rounds) > rounds  # the planned tail rounds ran empty
    assert plan.trace == plan.schedule.steps   # the framework's steps, in its order
    if config.method == "iv":   # only the kept links are recoded, into the kept slots
        names = [step.name for step in plan.trace]
        assert names.index("write_minimum") < names.index("recode_kept")
        assert plan.lowering.outputs["recoded.weight"].shape == (plan.capacities.kept,)


def test_a_plan_too_small_reports_an_overflow_and_is_rebuilt():
    """Capacities below what the scene needs raise the status's overflow flag (no error, no
    write past a buffer); the planned path then runs the staged flow and plans anew."""
    backend = TorchBackend("cpu")
    config = LinkConfig(64, 1 / 16, "iv")
    scene = backend.upload(SceneGeometry.build(cornell_box(), config))
    _, staged = link_creation(backend, cornell_box(), config)
    path = backend.fused_paths[StageGroup.LINK_CREATION]
    path(scene)
    key, plan = next(iter(path.cache.plans.items()))
    capacities = plan.capacities
    for tight in (replace(capacities, rounds=capacities.rounds[:-2]),
                  replace(capacities, links=len(staged.links) // 2),
                  replace(capacities, patches=len(staged.tree.key) - 1),
                  replace(capacities, kept=len(staged.recoded.src) - 1)):
        assert path.build(scene, tight).replay(scene).overflow, tight
    path.cache.put(key, path.build(scene, replace(capacities, links=16)))
    links, tree, recoded, _ = path(scene)
    assert (path.rebuilds, path.replays) == (2, 0)
    _assert_same_link_creation(_host(backend, links, tree, recoded), staged)


def test_a_scene_without_final_links_replays_an_empty_plan():
    """Two random faces that see no link at A_min 1/16: the replay's free slots hold a root
    link, so the bin search and recode of the spare slots stay finite, and the result is empty
    like the staged one."""
    backend = TorchBackend("cpu")
    config = LinkConfig(16, 1 / 16, "iv")
    scene = random_scene(1, num_faces=2)
    _, staged = link_creation(backend, scene, config)
    assert len(staged.links) == 0
    for _ in range(2):
        _, fast = link_creation(backend, scene, config, "fast")
        assert len(fast.links) == 0 and len(fast.recoded.src) == 0
    path = backend.fused_paths[StageGroup.LINK_CREATION]
    assert (path.rebuilds, path.replays) == (1, 1)


def test_the_cpu_plans_the_observed_sizes_and_replays_them():
    from framework.flow.capacity import SLACK

    backend = TorchBackend("cpu")
    config = LinkConfig(64, 1 / 16, "ar")
    _, first = link_creation(backend, cornell_box(), config, "fast")
    _, again = link_creation(backend, cornell_box(), config, "fast")
    path = backend.fused_paths[StageGroup.LINK_CREATION]
    (plan,) = path.cache.plans.values()
    assert (path.rebuilds, path.replays) == (1, 1)
    assert plan.capacities.links == len(first.links) + SLACK  # no growth on the CPU
    assert again.links.as_set() == first.links.as_set()


def test_the_cpu_threads_come_from_the_environment_where_set(monkeypatch):
    from framework.core.errors import ConfigError

    threads = torch.get_num_threads()
    try:
        monkeypatch.setenv(devices.THREADS_VARIABLE, "2")
        TorchBackend("cpu")
        assert torch.get_num_threads() == 2
        assert "2 threads" in devices.devices()[0].description
        monkeypatch.setenv(devices.THREADS_VARIABLE, "zero")
        with pytest.raises(ConfigError, match="LINKBENCH_TORCH_THREADS: got 'zero'"):
            TorchBackend("cpu")
    finally:
        torch.set_num_threads(threads)


def test_an_upload_batch_packs_every_array_into_one_copy_with_its_values():
    """``upload.Batch`` packs arrays of three dtypes and shapes (a 0-d one included) into one
    buffer, as an upload to CUDA does, and gives back the values the unpacked path gives."""
    from backends.torch.scene import FLOAT, GEOMETRY, INDEX
    from backends.torch.scene_upload import Batch

    rng = np.random.default_rng(4)
    arrays = [(rng.normal(size=(5, 3)), FLOAT), (np.float64(0.1), FLOAT),
              (rng.integers(-9, 9, size=7), INDEX), (rng.normal(size=(3,)), GEOMETRY),
              (rng.normal(size=(0, 3)), FLOAT)]
    batch = Batch()
    for array, dtype in arrays:
        batch.add(array, dtype)
    packed = batch.send(torch.device("cpu"), pack=True)
    plain = batch.send(torch.device("cpu"), pack=False)
    for (array, dtype), a, b in zip(arrays, packed, plain):
        assert a.dtype == b.dtype == dtype and a.shape == b.shape == np.shape(array)
        assert torch.equal(a, b)
        assert torch.equal(a, torch.as_tensor(array).to(dtype))   # torch's own rounding


def test_a_replay_copies_only_what_moves_with_the_faces():
    """Two poses of the dynamic scene share a plan key and one Layout: every table that a replay
    does not copy (``upload.refresh``, the posed buffer) is the layout's own tensor in both,
    and the posed ones differ."""
    from backends.torch.scene_upload import Uploads
    from framework.harness.sweep.animation_file import load_animated_scenario
    from tests.conftest import ROOT

    scenario = load_animated_scenario(ROOT / "scenarios/dynamic.yaml")
    uploads = Uploads()
    scenes = [uploads.upload(SceneGeometry.build(scenario.animation.frame(t), scenario.config),
                             torch.device("cpu")) for t in (0.0, 0.9)]
    assert fast.plan_key(scenes[0]) == fast.plan_key(scenes[1])
    a, b = scenes
    assert a.layout is b.layout
    fixed = ["face", "level", "parent", "child0", "half"]
    assert all(getattr(a.nodes, name) is getattr(b.nodes, name) for name in fixed)
    assert a.level_nodes is b.level_nodes and a.tree_offset is b.tree_offset
    assert a.posed.data_ptr() != b.posed.data_ptr()   # both alive: two buffers
    assert not torch.equal(a.nodes.centre, b.nodes.centre)
    assert not torch.equal(a.faces.origin, b.faces.origin)


def test_a_moving_scene_replays_one_plan_with_the_staged_links():
    """Poses of the dynamic scene share a plan key: after the first, fast link creation replays
    the plan (refreshed with the new pose) and gives each pose's staged link set and tree."""
    from framework.core.timing import StageTimer
    from framework.flow.pipeline import create_links
    from framework.harness.sweep.animation_file import load_animated_scenario
    from tests.conftest import ROOT

    backend = TorchBackend("cpu")
    scenario = load_animated_scenario(ROOT / "scenarios/dynamic.yaml")
    config = LinkConfig(16, 1 / 64, "ar", push_down=1)
    timer = StageTimer(backend.clock(), enabled=False)
    for t in (0.0, 0.4, 1.1):
        geometry = SceneGeometry.build(scenario.animation.frame(t), config)
        staged = create_links(backend, geometry, timer, "staged")
        fast = create_links(backend, geometry, timer, "fast")
        assert (backend.links_to_host(fast.links).as_set()
                == backend.links_to_host(staged.links).as_set()), t
        assert np.array_equal(backend.tree_to_host(fast.tree).key,
                              backend.tree_to_host(staged.tree).key), t
    path = backend.fused_paths[StageGroup.LINK_CREATION]
    assert path.replays >= 1 and len(path.cache.plans) == 1
