"""Fused paths, driven by what each backend declares: for every backend x device and every
StageGroup its instance declares fused, the fast mode must give the staged mode's result and the
reference's. The harness and capacity-planning logic runs on a fake (``tests.fakes``) everywhere,
GPU or not."""

from __future__ import annotations

import functools

import numpy as np
import pandas as pd
import pytest

from framework.core.config import LinkConfig
from framework.core.geometry import BinTables, SceneGeometry
from framework.core.randomscene import random_scene
from framework.core.registry import create_backend
from framework.core.stages import StageGroup
from framework.core.timing import StageTimer
from framework.flow import capacity
from framework.flow.pipeline import create_links, untimed
from framework.harness.gate.conformance import compare_light, compare_link_creation
from framework.harness.measure.point import measure_point
from framework.harness.measure.repetition import LINK_CREATION
from framework.harness.measure.runs import light_run, link_creation
from framework.harness.sweep.scenario import Measure
from tests.conftest import backend_device_params, cornell_box
from tests.fakes import FusedReference

LINK_CONFIGS = [LinkConfig(64, 1 / 64, "ar"), LinkConfig(64, 1 / 64, "iv"),
                LinkConfig(64, 1 / 64, "ar", push_down=1)]
BOUNCES = 2


def _scene(key: str):
    return cornell_box() if key == "box" else random_scene(int(key))


@functools.cache
def _reference(key: str, config: LinkConfig):
    return link_creation(create_backend("reference", "cpu"), _scene(key), config)[1]


@functools.cache
def _reference_light(key: str, config: LinkConfig):
    return light_run(create_backend("reference", "cpu"), _scene(key), config, BOUNCES).field


FAKE = "fused-reference"
TARGETS = backend_device_params() + [pytest.param((FAKE, "cpu"), id=f"{FAKE}-cpu")]


def _declaring(target, group: StageGroup):
    name, device = target
    backend = FusedReference(device) if name == FAKE else create_backend(name, device)
    if group not in backend.capabilities.fused:
        pytest.skip(f"{name} on {device} declares no fused {group}")
    return backend


def _agree(got, want, config: LinkConfig, what: str) -> None:
    result = compare_link_creation(got, want, BinTables.build(config).cosine_weight)
    assert result.ok, f"{what}: {result}"


# The mode in which each group's fused path runs: ``fast`` fuses all link creation where
# declared, ``refinement`` fuses the refinement alone.
MODE_OF = {StageGroup.LINK_REFINEMENT: "refinement", StageGroup.LINK_CREATION: "fast"}


@pytest.mark.parametrize("group", list(MODE_OF))
@pytest.mark.parametrize("scene_key", ["box", "2"])
@pytest.mark.parametrize("config", LINK_CONFIGS, ids=lambda c: c.label().replace(" ", "_"))
@pytest.mark.parametrize("target", TARGETS)
def test_fused_link_paths_equal_staged_and_reference(target, group, scene_key, config):
    backend = _declaring(target, group)
    _, staged = link_creation(backend, _scene(scene_key), config, "staged")
    results = []
    for call in range(2):  # the first call plans, the second replays
        _, fast = link_creation(backend, _scene(scene_key), config, MODE_OF[group])
        _agree(fast, staged, config, f"fast call {call} vs staged")
        _agree(fast, _reference(scene_key, config), config, f"fast call {call} vs reference")
        results.append(fast)
    replayed = compare_link_creation(results[1], results[0])
    assert replayed.ok and replayed.mismatched_links == 0, f"replay vs first call: {replayed}"


def _shrunk(plan: capacity.CapacityPlan, scale: float) -> capacity.CapacityPlan:
    def s(n: int) -> int:
        return int(n * scale)
    return capacity.CapacityPlan(rounds=(plan.rounds[0], *(s(n) for n in plan.rounds[1:])),
                                 links=s(plan.links), pushed=tuple(s(n) for n in plan.pushed),
                                 patches=plan.patches, kept=s(plan.kept), chunks=plan.chunks)


@pytest.mark.parametrize("target", TARGETS)
def test_a_plan_that_overflows_is_replayed_regrown_with_the_staged_links(target):
    """Every backend's own plans: a plan at 0.6 of the planned capacities (below what the scene
    needs) overflows; the regrown plan (twice that, one more round) replays the staged links,
    or, where the backend observes at once instead, the staged run does."""
    backend = _declaring(target, StageGroup.LINK_CREATION)
    config = LinkConfig(64, 1 / 64, "iv", push_down=1)
    geometry = SceneGeometry.build(cornell_box(), config)
    scene = backend.upload(geometry)
    # The fake counts its calls around the path; its path itself is ``creation``.
    path = backend.creation if isinstance(backend, FusedReference) else backend.fused(
        StageGroup.LINK_CREATION)
    path(scene)
    key, plan = next(iter(path.cache.plans.items()))
    small = path.build(scene, _shrunk(plan.capacities, 0.6))
    assert small.replay(scene).overflow
    path.cache.put(key, small)
    links = backend.links_to_host(path(scene)[0]).as_set()
    expected = (1, 1, 0) if path.regrowth is not None else (2, 0, 0)
    assert (path.rebuilds, path.regrowths, path.replays) == expected
    _, staged = link_creation(backend, cornell_box(), config, "staged")
    assert links == staged.links.as_set()


@pytest.mark.parametrize("target", TARGETS)
@pytest.mark.parametrize("method", ["ar", "iv"])
def test_fused_bounce_equals_staged_and_reference(target, method):
    backend = _declaring(target, StageGroup.BOUNCE)
    config = LinkConfig(64, 1 / 64, method)
    staged = light_run(backend, cornell_box(), config, BOUNCES, "staged").field
    fast = light_run(backend, cornell_box(), config, BOUNCES, "fast").field
    for want, what in ((staged, "staged"), (_reference_light("box", config), "reference")):
        result = compare_light(fast, want)
        assert result.ok, f"fast vs {what}: {result}"


# ----- the harness's fast mode and the capacity plans, on the fake ----------------------------
def test_each_mode_calls_the_fused_paths_it_allows():
    backend = FusedReference()
    geometry = SceneGeometry.build(cornell_box(), LinkConfig(64, 1 / 16, "ar"))
    calls = {}
    for mode in ("staged", "refinement", "fast"):
        before = dict(backend.fused_calls)
        timer = StageTimer(backend.clock())
        create_links(backend, geometry, timer, mode)
        calls[mode] = {g for g, n in backend.fused_calls.items() if n > before[g]}
        calls[mode + " rows"] = set(timer.calls)
    assert calls["staged"] == set() and "oracle" in calls["staged rows"]
    assert calls["refinement"] == {StageGroup.LINK_REFINEMENT}
    assert {"link_refinement", "recode_links"} <= calls["refinement rows"]
    assert "oracle" not in calls["refinement rows"]
    assert calls["fast"] == {StageGroup.LINK_CREATION}
    assert calls["fast rows"] == {"upload", "link_creation"}


def test_a_fused_last_mode_keeps_the_staged_counts():
    """A fused link creation reports neither IV's count before the reduction nor the queue
    lengths; the point keeps them from its staged mode."""
    geometry = SceneGeometry.build(cornell_box(), LinkConfig(64, 1 / 16, "iv"))
    measure = Measure(modes=("staged", "fast"), warmup=0, repeats=1, bounces=0)
    point = measure_point(FusedReference(), geometry, measure, None)
    counts = point.result.counts
    assert counts.num_links_before_reduction > counts.num_links
    assert counts.queue_lengths and counts.queue_lengths[0] == len(geometry.initial_links[0])
    rows = pd.DataFrame(point.rows)
    fast = rows[(rows["mode"] == "fast") & (rows["phase"] == "measure")]
    assert set(fast["stage"]) == {LINK_CREATION}


def test_a_planned_path_replays_then_rebuilds_on_overflow():
    backend = FusedReference(capacity_scale=1.0)
    config = LinkConfig(64, 1 / 64, "ar")
    scene = backend.upload(SceneGeometry.build(cornell_box(), config))
    path = backend.creation
    first = path(scene)
    second = path(scene)
    assert (path.rebuilds, path.replays) == (1, 1)
    staged = create_links(backend.stages, scene.geometry, untimed(backend), "staged", scene)
    for result in (first, second):
        np.testing.assert_array_equal(backend.links_to_host(result[0]).sender,
                                      backend.links_to_host(staged.links).sender)
        assert result[3] == staged.counts.rounds

    tight = FusedReference(capacity_scale=0.5)  # every plan too small for what it planned for
    tight.creation(scene)
    tight.creation(scene)
    assert (tight.creation.rebuilds, tight.creation.replays) == (2, 0)


def test_an_overflowing_replay_is_replayed_regrown_before_any_staged_run():
    backend = FusedReference()
    config = LinkConfig(64, 1 / 64, "iv", push_down=1)
    scene = backend.upload(SceneGeometry.build(cornell_box(), config))
    path = backend.creation
    path(scene)                                     # observes and plans
    key, plan = next(iter(path.cache.plans.items()))
    full = plan.capacities
    small = capacity.CapacityPlan(rounds=full.rounds[:-2], links=full.links // 2,
                                  pushed=tuple(n // 2 for n in full.pushed),
                                  patches=full.patches, kept=full.kept // 2)
    path.cache.put(key, type(plan)(backend, small, link_creation=True))
    result = path(scene)
    assert (path.rebuilds, path.regrowths, path.replays) == (1, 1, 0)
    grown = path.cache.get(key).capacities
    assert grown == capacity.regrown(small, int(scene.geometry.tree.size))
    assert len(grown.rounds) == len(small.rounds) + 1 and grown.links == 2 * small.links + capacity.SLACK
    staged = create_links(backend.stages, scene.geometry, untimed(backend), "staged", scene)
    np.testing.assert_array_equal(backend.links_to_host(result[0]).sender,
                                  backend.links_to_host(staged.links).sender)
    path(scene)
    assert (path.rebuilds, path.regrowths, path.replays) == (1, 1, 1)


def test_capacities_grow_with_floors_and_one_more_round():
    sizes = capacity.Sizes(rounds=(30, 1000, 4000, 100), links=5000, patches=700, pushed=(9000,),
                           kept=0)
    plan = capacity.plan_capacities(sizes, tree_size=600)
    floor = int(4000 * capacity.TAIL_FRACTION) + capacity.SLACK
    assert plan.rounds == (30, capacity.grow(1000), capacity.grow(4000), floor, floor)
    assert plan.links == capacity.grow(5000) > 5000
    assert plan.pushed == (capacity.grow(9000),)
    assert plan.patches == 600  # never beyond T
    assert capacity.grow(0) == capacity.SLACK


def test_the_plan_cache_keeps_the_most_recent_plans():
    cache = capacity.PlanCache(size=2)
    for key in "abc":
        cache.put(key, key.upper())
    assert cache.get("a") is None and cache.get("b") == "B"
    cache.put("d", "D")  # "b" was used last, so "c" goes
    assert cache.get("c") is None and cache.get("b") == "B" and cache.get("d") == "D"


def test_room_is_exact_at_first_then_grown_once_outgrown():
    from framework.flow.pool_capacity import Room, fits

    room = Room(keys=2)
    assert room.capacities("tree", (100, 10)) == (100, 10)       # exact the first time
    assert room.capacities("tree", (90, 10)) == (100, 10)        # fits: kept
    assert room.capacities("tree", (101, 9)) == (capacity.grow(101), capacity.grow(9))
    assert room.capacities("tree", (140, 200)) == (capacity.grow(101), capacity.grow(9))
    assert room.capacities("tree", (140, 10, 3)) == tuple(map(capacity.grow, (140, 10, 3)))
    assert room.capacity("other", 7) == 7
    assert fits(capacity.grow(10), 10) and not fits(2 * capacity.grow(10) + 1, 10)
    assert room.capacity("big", 10_000) == 10_000
    assert room.capacity("big", 1000) == capacity.grow(1000)     # far too large: grown anew
    assert Room(grow_first=True).capacity("tree", 100) == capacity.grow(100)
