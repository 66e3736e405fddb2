"""The face-level cull of the root round (``framework.flow.roots``): on every backend a chunk's
root links are exactly the pairs that pass the root oracle's two CULL tests, in pair order,
checked against an independent NumPy evaluation of those tests; a culled pair is never
materialised; and the final links are still the reference's, staged and fast, one chunk and
many."""

from __future__ import annotations

import dataclasses
import functools

import numpy as np
import pytest

from framework.core.config import LinkConfig
from framework.core.geometry import EPS_RELATIVE_TO_DIAGONAL, SceneGeometry
from framework.core.randomscene import random_scene
from framework.core.registry import create_backend
from framework.flow.roots import num_root_pairs, root_chunks, root_faces
from framework.harness.measure.runs import host_link_creation, link_creation
from tests.conftest import backend_device_params, cornell_box

SCENES = {"box": cornell_box, "random": functools.partial(random_scene, 7, 14)}
CONFIGS = [LinkConfig(16, 1 / 16, "ar"), LinkConfig(16, 1 / 16, "iv")]
#: Pairs a chunk for the chunked runs: the box's 240 pairs in 15 chunks, the random's 182 in 12.
TINY = "16"


def _corners(geometry: SceneGeometry) -> np.ndarray:
    """(F, 4, 3) float64: each face's corners o, o + u, o + u + v, o + v."""
    f = geometry.faces
    return np.stack([f.origin, f.origin + f.u, f.origin + f.u + f.v, f.origin + f.v], axis=1)


def kept_pairs(geometry: SceneGeometry, start: int, count: int) -> set[tuple[int, int]]:
    """The (sender face, receiver face) of pairs ``start .. start + count - 1`` that pass
    ALGORITHM.md 4's two CULL tests, evaluated here in float64 from the face records:
    ``max h_s > eps`` and (AR) ``max |h_r| > eps`` or (IV) ``max h_r > eps``."""
    f = geometry.faces
    s, r = root_faces(f.count, start, count)
    corners = _corners(geometry)
    h_s = np.einsum("nkc,nc->nk", corners[s] - f.origin[r][:, None, :], f.normal[r])
    h_r = np.einsum("nkc,nc->nk", corners[r] - f.origin[s][:, None, :], f.normal[s])
    if geometry.config.method == "ar":
        h_r = np.abs(h_r)
    low = np.minimum(f.box_min[s], f.box_min[r])
    high = np.maximum(f.box_max[s], f.box_max[r])
    eps = EPS_RELATIVE_TO_DIAGONAL * np.linalg.norm(high - low, axis=1)
    keep = (h_s.max(axis=1) > eps) & (h_r.max(axis=1) > eps)
    return set(zip(s[keep].tolist(), r[keep].tolist()))


def _face_pairs(backend, geometry: SceneGeometry, links) -> list[tuple[int, int]]:
    """A backend's root links as (sender face, receiver face), in their order."""
    host = backend.links_to_host(links)
    offset = geometry.tree.offset
    face = {int(t): k for k, t in enumerate(offset[:-1])}
    return [(face[int(a)], face[int(b)]) for a, b in zip(host.sender, host.receiver)]


@pytest.mark.parametrize("scene_key", list(SCENES))
@pytest.mark.parametrize("config", CONFIGS, ids=lambda c: c.method)
def test_root_links_are_the_pairs_the_cull_tests_keep(backend_device, config, scene_key):
    name, device = backend_device
    geometry = SceneGeometry.build(SCENES[scene_key](), config)
    backend = create_backend(name, device)
    scene = backend.upload(geometry)
    pairs = num_root_pairs(geometry.faces.count)
    for start, count in ((0, pairs), *root_chunks(geometry.faces.count, int(TINY))):
        got = _face_pairs(backend, geometry, backend.root_links(scene, start, count))
        assert set(got) == kept_pairs(geometry, start, count), (start, count)
        order = [p for p in zip(*(a.tolist() for a in root_faces(geometry.faces.count,
                                                                  start, count)))
                 if p in set(got)]
        assert got == order, f"root links of {start}+{count} not in pair order"


@pytest.mark.parametrize("config", CONFIGS, ids=lambda c: c.method)
def test_a_culled_pair_is_never_materialised(backend_device, config):
    name, device = backend_device
    geometry = SceneGeometry.build(cornell_box(), config)
    backend = create_backend(name, device)
    scene = backend.upload(geometry)
    pairs = num_root_pairs(geometry.faces.count)
    made = backend.num_links(backend.root_links(scene, 0, pairs))
    assert made == len(kept_pairs(geometry, 0, pairs)) < pairs
    assert backend.num_links(backend.initial_links(scene)) == made


@functools.cache
def _reference(scene_key: str, config: LinkConfig):
    return host_link_creation("reference", "cpu", SCENES[scene_key](), config)[1]


@pytest.mark.parametrize("mode", ["staged", "fast"])
@pytest.mark.parametrize("chunk", ["one", TINY])
@pytest.mark.parametrize("scene_key", list(SCENES))
@pytest.mark.parametrize("config", CONFIGS, ids=lambda c: c.method)
def test_the_final_links_are_still_the_references(backend_device, config, scene_key, chunk,
                                                  mode, monkeypatch):
    if chunk != "one":
        monkeypatch.setenv("LINKBENCH_ROOT_CHUNK", chunk)
    name, device = backend_device
    backend = create_backend(name, device)
    want = _reference(scene_key, config)
    for call in range(2 if mode == "fast" else 1):  # fast: the first call plans, then replays
        _, got = link_creation(backend, SCENES[scene_key](), config, mode)
        assert got.links.as_set() == want.links.as_set(), f"call {call}"
        np.testing.assert_array_equal(got.tree.key, want.tree.key)
        assert len(got.recoded.src) == len(want.recoded.src)


@pytest.mark.parametrize("name", ["warp", "torch", "opencl"])
def test_a_fast_plan_sizes_round_0_by_the_surviving_root_links(name, monkeypatch):
    """The plan's round-0 slots follow the root links that survive (grown, at most a chunk's
    pairs), its replays give the reference's links, and root links past round 0's slots
    overflow into a regrown plan (no staged run)."""
    from framework.core.stages import StageGroup
    from framework.flow.capacity import SLACK

    params = {p.values[0][0]: p.values[0][1] for p in backend_device_params(False)
              if not p.marks}
    if name not in params:
        pytest.skip(f"{name} is not available")
    monkeypatch.setenv("LINKBENCH_ROOT_CHUNK", "1024")
    config = LinkConfig(16, 1 / 4, "iv")
    geometry = SceneGeometry.build(random_scene(3, 60), config)
    backend = create_backend(name, params[name])
    scene = backend.upload(geometry)
    fused = backend.fused(StageGroup.LINK_CREATION)
    fused(scene)
    plan = next(iter(fused.cache.plans.values()))
    chunks = root_chunks(geometry.faces.count)
    most = max(len(kept_pairs(geometry, s, c)) for s, c in chunks)
    assert plan.capacities.rounds[0] == min(int(most * fused.growth) + SLACK, 1024) < 1024
    want = _reference_of(random_scene(3, 60), config)
    _, got = link_creation(backend, random_scene(3, 60), config, "fast")
    assert got.links.as_set() == want
    key = fused.key(scene)
    small = dataclasses.replace(plan.capacities, rounds=(most - 100, *plan.capacities.rounds[1:]))
    fused.cache.put(key, fused.build(scene, small))
    links = fused(scene)[0]
    # the overflow seen: regrown where the backend regrows, else observed anew
    assert (fused.regrowths, fused.rebuilds) == ((1, 1) if fused.regrowth else (0, 2))
    assert fused.cache.get(key).capacities.rounds[0] >= most
    assert backend.links_to_host(links).as_set() == want


def _reference_of(scene, config: LinkConfig) -> set:
    return host_link_creation("reference", "cpu", scene, config)[1].links.as_set()


def _turned(scene, name: str):
    """``scene`` with its face ``name`` facing the other way (u and v swapped: the same area
    and TREE layout, other pairs culled)."""
    faces = tuple(dataclasses.replace(f, u=f.v, v=f.u) if f.name == name else f
                  for f in scene.faces)
    assert sum(f.name == name for f in scene.faces) == 1
    return dataclasses.replace(scene, faces=faces)


@pytest.mark.parametrize("chunk", ["one", TINY, "none"])
@pytest.mark.parametrize("config", CONFIGS, ids=lambda c: c.method)
def test_a_plan_replayed_on_a_moved_scene_culls_its_pairs_anew(backend_device, config, chunk,
                                                              monkeypatch):
    """A fast plan made on one scene and replayed on a scene of the same TREE layout whose
    faces turned (as a moving scene's frames do) culls the moved scene's pairs: its links are
    the reference's of that scene, not those of the pairs culled when it was planned. (The box
    with its floor turned away plans; the box with its ceiling turned away replays: the
    floor's pairs culled when planned survive now, with about as many links. ``none``: a plan
    of no root chunks, whose ``start`` makes every root link.)"""
    from framework.core.stages import StageGroup

    if chunk == TINY:
        monkeypatch.setenv("LINKBENCH_ROOT_CHUNK", chunk)
    name, device = backend_device
    backend = create_backend(name, device)
    planned, moved = _turned(cornell_box(), "floor"), _turned(cornell_box(), "ceiling")
    first, then = (SceneGeometry.build(s, config) for s in (planned, moved))
    assert np.array_equal(first.tree.offset, then.tree.offset)
    pairs = num_root_pairs(first.faces.count)
    assert kept_pairs(then, 0, pairs) - kept_pairs(first, 0, pairs), "no pair culled anew"
    link_creation(backend, planned, config, "fast")   # plans
    fused = backend.fused(StageGroup.LINK_CREATION)
    if fused is not None and chunk == "none":   # a plan of no chunks: every root link at start
        scene = backend.upload(first)
        key, plan = fused.key(scene), fused.cached(scene)
        whole = dataclasses.replace(plan.capacities, chunks=(),
                                    rounds=(pairs, *plan.capacities.rounds[1:]))
        fused.cache.put(key, fused.build(scene, whole))
        del scene
    _, got = link_creation(backend, moved, config, "fast")   # replays the plan
    if fused is not None:   # the reference plans nothing: its staged flow culls every call
        assert (fused.regrowths, fused.rebuilds) == (0, 1), "the moved scene was planned anew"
    assert got.links.as_set() == _reference_of(moved, config)


def test_a_scene_whose_every_pair_is_culled_counts_one_round_in_every_mode(backend_device):
    """Two faces back to back: every root pair is culled before it is queued, no link is made,
    and every mode counts the one root round the staged flow counts (a fast replay too)."""
    floor = cornell_box().faces[0]
    under = dataclasses.replace(floor, name="under", u=floor.v, v=floor.u,
                                origin=(floor.origin[0], floor.origin[1] - 1.0, floor.origin[2]))
    scene = dataclasses.replace(cornell_box(), faces=(floor, under))
    name, device = backend_device
    backend = create_backend(name, device)
    config = LinkConfig(16, 1 / 16, "ar")
    assert not kept_pairs(SceneGeometry.build(scene, config), 0, 2)
    for mode in ("staged", "fast", "fast"):   # fast: plans, then replays
        created, got = link_creation(backend, scene, config, mode)
        assert not got.links.as_set() and created.counts.rounds == 1, mode
