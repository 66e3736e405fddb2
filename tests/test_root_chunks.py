"""The root round in chunks (``framework.flow.roots``): the pair index, and on every backend the
same link set with a tiny root chunk (many chunks) as with one chunk, staged and fast, AR and
IV, with and without push-down, on the box and on a random scene; a backend that declares only
``initial_links`` still runs, as one chunk; the estimates count the root round."""

from __future__ import annotations

import dataclasses
import functools

import numpy as np
import pytest

from framework.core.config import LinkConfig
from framework.core.errors import ConfigError
from framework.core.geometry import SceneGeometry
from framework.core.randomscene import random_scene
from framework.core.registry import create_backend
from framework.core.stages import Backend, StageGroup
from framework.flow.pipeline import chunked_roots, create_links, refine_links, untimed
from framework.flow.roots import num_root_pairs, root_chunk, root_chunks, root_faces, root_pairs
from framework.harness.measure.runs import link_creation
from tests.conftest import backend_device_params, cornell_box
from tests.fakes import FusedReference

SCENES = {"box": cornell_box, "random": functools.partial(random_scene, 5, 12)}
CONFIGS = [LinkConfig(64, 1 / 64, "ar"), LinkConfig(64, 1 / 64, "iv"),
           LinkConfig(64, 1 / 64, "ar", push_down=1), LinkConfig(64, 1 / 64, "iv", push_down=1)]
#: Pairs a chunk in the tests: the box's 240 pairs in 15 chunks, the random scene's 132 in 9.
TINY = "16"


def test_the_pair_index_is_sender_major_over_distinct_faces():
    sender, receiver = root_faces(5, 0, num_root_pairs(5))
    want = [(s, r) for s in range(5) for r in range(5) if s != r]
    assert list(zip(sender.tolist(), receiver.tolist())) == want
    geometry = SceneGeometry.build(cornell_box(), LinkConfig(16, 1 / 16, "ar"))
    full = np.stack(geometry.initial_links)
    chunks = root_chunks(geometry.faces.count, 16)
    parts = [np.stack(root_pairs(geometry.tree.offset, *c)) for c in chunks]
    np.testing.assert_array_equal(np.concatenate(parts, axis=1), full)


def test_chunks_cover_every_pair_once_and_bad_ranges_are_refused(monkeypatch):
    assert root_chunks(17, 100) == ((0, 100), (100, 100), (200, 72))
    assert root_chunks(1, 16) == ((0, 0),)
    monkeypatch.setenv("LINKBENCH_ROOT_CHUNK", "64")
    assert root_chunk() == 64 and len(root_chunks(17)) == 5
    monkeypatch.setenv("LINKBENCH_ROOT_CHUNK", "100")
    with pytest.raises(ConfigError, match="LINKBENCH_ROOT_CHUNK"):
        root_chunk()
    with pytest.raises(ValueError, match="not within the 272 pairs of 17 faces"):
        root_faces(17, 260, 13)
    with pytest.raises(ValueError, match="at least 1 pair"):
        root_chunks(17, 0)


TARGETS = backend_device_params() + [pytest.param(("fused-reference", "cpu"),
                                                  id="fused-reference-cpu")]


def _backend(target) -> Backend:
    name, device = target
    return FusedReference(device) if name == "fused-reference" else create_backend(name, device)


@pytest.mark.parametrize("mode", ["staged", "refinement", "fast"])
@pytest.mark.parametrize("scene_key", list(SCENES))
@pytest.mark.parametrize("config", CONFIGS, ids=lambda c: c.label().replace(" ", "_"))
@pytest.mark.parametrize("target", TARGETS)
def test_a_tiny_root_chunk_gives_the_link_set_of_one_chunk(target, config, scene_key, mode,
                                                           monkeypatch):
    scene = SCENES[scene_key]()
    _, whole = link_creation(_backend(target), scene, config, mode)
    monkeypatch.setenv("LINKBENCH_ROOT_CHUNK", TINY)
    backend = _backend(target)
    assert chunked_roots(backend), f"{target[0]} makes no root links a chunk at a time"
    for call in range(2):  # fast: the first call plans, the second replays
        result, chunked = link_creation(backend, scene, config, mode)
        assert chunked.links.as_set() == whole.links.as_set(), f"call {call}"
        assert len(chunked.recoded.src) == len(whole.recoded.src), f"call {call}"
        np.testing.assert_array_equal(chunked.tree.key, whole.tree.key)


#: The other form of each backend's planned rounds on the CPU (its default is tested above).
OTHER_FORMS = [("warp", "cpu", "LINKBENCH_WARP_ROUNDS", "one-pass"),
               ("opencl", "opencl:pocl", "LINKBENCH_OPENCL_ROUNDS", "three-pass")]


@pytest.mark.parametrize("config", CONFIGS[1:3], ids=lambda c: c.label().replace(" ", "_"))
@pytest.mark.parametrize("form", OTHER_FORMS, ids=lambda f: f"{f[0]}-{f[3]}")
def test_the_other_round_form_chains_the_chunks_too(form, config, monkeypatch):
    """Warp's one-pass rounds (CUDA's default) and OpenCL's three-pass ones carry the final
    links' length and the rounds from chunk to chunk on the device."""
    name, device, variable, value = form
    params = [p.values[0] for p in backend_device_params(include_reference=False)
              if not p.marks]
    if (name, device) not in params:
        pytest.skip(f"{name} on {device} is not available")
    monkeypatch.setenv(variable, value)
    _, whole = link_creation(create_backend(name, device), cornell_box(), config, "fast")
    monkeypatch.setenv("LINKBENCH_ROOT_CHUNK", TINY)
    backend = create_backend(name, device)
    for call in range(2):
        result, chunked = link_creation(backend, cornell_box(), config, "fast")
        assert chunked.links.as_set() == whole.links.as_set(), f"call {call}"
    plan = next(iter(backend.fused(StageGroup.LINK_CREATION).cache.plans.values()))
    assert len(plan.capacities.chunks) == 15
    assert plan.lowering.one_pass == (value == "one-pass")


def test_the_rounds_are_the_most_of_any_chunk_and_the_queues_are_summed(monkeypatch):
    backend = create_backend("reference", "cpu")
    scene = backend.upload(SceneGeometry.build(cornell_box(), LinkConfig(64, 1 / 64, "ar")))
    whole: list[int] = []
    links, rounds = refine_links(backend, scene, untimed(backend), whole)
    monkeypatch.setenv("LINKBENCH_ROOT_CHUNK", TINY)
    summed: list[int] = []
    chunks: list[list[int]] = []
    chunked, most = refine_links(backend, scene, untimed(backend), summed, chunks)
    assert summed == whole and len(chunks) == 15 and [c[0] for c in chunks] == [16] * 15
    assert most == rounds == max(len(c) for c in chunks)
    assert len(chunked) == len(links)


class _OldStages(type(create_backend("reference", "cpu"))):
    """A backend that declares only ``initial_links`` (no ``root_links``)."""

    name = "old-stages"
    root_links = Backend.root_links


def test_a_backend_without_root_links_runs_its_root_round_as_one_chunk(monkeypatch):
    monkeypatch.setenv("LINKBENCH_ROOT_CHUNK", TINY)
    old = _OldStages("cpu")
    assert not chunked_roots(old)
    geometry = SceneGeometry.build(cornell_box(), LinkConfig(64, 1 / 64, "iv"))
    got = create_links(old, geometry, untimed(old))
    want = create_links(create_backend("reference", "cpu"), geometry, untimed(old))
    assert old.links_to_host(got.links).as_set() == old.links_to_host(want.links).as_set()
    assert got.counts.queue_lengths == want.counts.queue_lengths


def test_the_time_estimate_counts_the_root_pairs(monkeypatch):
    from framework.cli.commands import scenarios
    from framework.harness.sweep.scenario import load_scenario, shipped_scenarios

    smoke = load_scenario(shipped_scenarios()["smoke"])
    large = dataclasses.replace(smoke, scene=random_scene(1, 3000, sides=(0.2, 0.6), extent=6.0))
    full = scenarios.estimate_seconds(large)
    monkeypatch.setattr(scenarios, "ROOT_PAIR_COST", {"reference": 0.0})
    monkeypatch.setattr(scenarios, "ACCELERATED_ROOT_PAIR_COST", 0.0)
    # at least the gate's reference run of the 9 million pairs, 2.7 us each
    assert full - scenarios.estimate_seconds(large) >= 2.7e-6 * num_root_pairs(3000)
