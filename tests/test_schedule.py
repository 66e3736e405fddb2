"""The fused schedule is the framework's: its steps, the plan that drives a lowering through
them, and the same steps in the same order on every backend that fuses link creation."""

from __future__ import annotations

import functools

import pytest

from framework.core.config import LinkConfig
from framework.core.randomscene import random_scene
from framework.core.registry import create_backend
from framework.core.stages import StageGroup
from framework.flow.capacity import CapacityPlan, ReplayStatus
from framework.flow.roots import root_chunks
from framework.flow.schedule import (STEPS, DeferredScheduledPlan, Lowering, ScheduledPlan, Step,
                                     link_creation_schedule, refinement_schedule, scheduled_plan)
from framework.harness.measure.runs import link_creation
from tests.conftest import backend_device_params, cornell_box

CAPACITIES = CapacityPlan(rounds=(240, 900, 300), links=2000, pushed=(3000, 5000), patches=700,
                          kept=1500)


def _names(steps) -> list[str]:
    return [step.name for step in steps]


def test_link_creation_schedule_orders_the_steps_of_the_paper():
    ar = link_creation_schedule(CAPACITIES, "ar")
    assert _names(ar.steps) == ["start", "round", "round", "round", "close_rounds", "mark",
                                "topology", "push_down", "push_down", "recode", "status"]
    rounds = [s for s in ar.steps if s.name == "round"]
    assert [(s.index, s.size, s.following) for s in rounds] == [(0, 240, 900), (1, 900, 300),
                                                                (2, 300, 0)]
    pushed = [s for s in ar.steps if s.name == "push_down"]
    assert [(s.index, s.size) for s in pushed] == [(0, 3000), (1, 5000)]


def test_iv_reduces_before_it_recodes_only_the_kept_links():
    iv = link_creation_schedule(CAPACITIES, "iv")
    names = _names(iv.steps)
    assert "recode" not in names
    assert names[-4:] == ["write_minimum", "keep_shortest", "recode_kept", "status"]
    assert [s.size for s in iv.steps if s.name in ("keep_shortest", "recode_kept")] == [1500] * 2


def test_every_step_is_described_and_an_unknown_method_is_refused():
    for schedule in (refinement_schedule(CAPACITIES), link_creation_schedule(CAPACITIES, "iv"),
                     link_creation_schedule(CAPACITIES, "ar")):
        assert set(_names(schedule.steps)) <= set(STEPS)
    with pytest.raises(ValueError, match="'ar' or 'iv', got 'xx'"):
        link_creation_schedule(CAPACITIES, "xx")
    assert Step("round", 2, 4096, 1024).label() == "round[2](4096->1024)"
    assert Step("root", 1, 16, start=16).label() == "root[1](16+16)"


def test_each_root_chunk_is_refined_through_the_planned_rounds_before_the_next():
    chunked = CapacityPlan(rounds=(16, 900, 300), links=2000, pushed=(3000,), patches=700,
                           kept=1500, chunks=((0, 16), (16, 16), (32, 8)))
    trace = link_creation_schedule(chunked, "iv").trace()
    per_chunk = ("round[0]({n}->900)", "round[1](900->300)", "round[2](300->0)")
    want = ["start"]
    for chunk, (start, count) in enumerate(chunked.chunks):
        want += [f"root[{chunk}]({start}+{count})", *(s.format(n=count) for s in per_chunk)]
    assert list(trace[:len(want)]) == want
    assert trace[len(want):len(want) + 3] == ("close_rounds", "mark", "topology")
    # without chunks (a backend whose root round is one queue of initial_links): no root step
    assert "root" not in _names(link_creation_schedule(CAPACITIES, "ar").steps)


class _Recording(Lowering):
    """A lowering that notes what it is asked to do."""

    def __init__(self, deferred: bool = False, missing: str = ""):
        self.calls: list[str] = []
        self.deferred = deferred
        self.missing = missing
        for name in STEPS:
            if name != missing:
                setattr(self, name, functools.partial(self._step, name))

    def _step(self, name: str, step: Step) -> None:
        self.calls.append(step.label())

    def capture(self, record):
        self.calls.append("capture")
        record()

    def launch(self, record):
        self.calls.append("launch")

    def refresh(self, scene):
        self.calls.append("refresh")

    def read_status(self):
        return [0, 7, 3, 0, 0]

    def result(self, status: ReplayStatus):
        return ("links", status.rounds)

    def pending(self):
        return ("links", "tree", "recoded")


def test_the_plan_drives_the_lowering_through_the_schedule_in_order():
    schedule = refinement_schedule(CapacityPlan(rounds=(10, 20), links=30))
    lowering = _Recording()
    plan = scheduled_plan(schedule, lowering)
    assert type(plan) is ScheduledPlan
    assert lowering.calls == ["capture", *schedule.trace()]
    assert plan.trace == schedule.steps
    status = plan.replay(scene=None)
    assert lowering.calls[-2:] == ["refresh", "launch"]
    assert (status.links, status.rounds) == (7, 3) and plan.result(status) == ("links", 3)
    deferred = scheduled_plan(schedule, _Recording(deferred=True))
    assert isinstance(deferred, DeferredScheduledPlan)
    assert deferred.pending() == ("links", "tree", "recoded")


def test_a_lowering_that_lacks_a_step_says_which():
    schedule = link_creation_schedule(CAPACITIES, "iv")
    with pytest.raises(NotImplementedError, match="lowers no step 'recode_kept'"):
        scheduled_plan(schedule, _Recording(missing="recode_kept"))


def _fusing_targets() -> list[tuple[str, str]]:
    """(backend, device) of every device present whose backend may fuse link creation."""
    targets = []
    for param in backend_device_params(include_reference=False):
        if not param.marks:
            targets.append(param.values[0])
    return targets


def _planned_steps(target: tuple[str, str], scene, config: LinkConfig):
    """The steps the backend's cached link-creation plan ran, after one planning call and one
    replay; None where the backend's instance does not fuse link creation."""
    backend = create_backend(*target)
    if StageGroup.LINK_CREATION not in backend.capabilities.fused:
        return None
    for _ in range(2):
        link_creation(backend, scene, config, "fast")
    path = backend.fused(StageGroup.LINK_CREATION)
    plan = next(reversed(path.cache.plans.values()))
    assert isinstance(plan, ScheduledPlan), f"{target}: its fused path is not the schedule's"
    assert plan.trace == plan.schedule.steps, f"{target} skipped or reordered steps"
    return tuple((step.name, step.index) for step in plan.trace)


SCENES = {"box": cornell_box, "random7": functools.partial(random_scene, 7, 10)}
CONFIGS = [LinkConfig(36, 1 / 16, "ar"), LinkConfig(36, 1 / 16, "iv"),
           LinkConfig(36, 1 / 16, "ar", push_down=1), LinkConfig(36, 1 / 16, "iv", push_down=2)]


@pytest.mark.parametrize("scene_key", list(SCENES))
@pytest.mark.parametrize("config", CONFIGS, ids=lambda c: c.label().replace(" ", "_"))
@pytest.mark.parametrize("chunk", ["default", "64"])
def test_every_backend_runs_the_same_steps_in_the_same_order(scene_key, config, chunk,
                                                            monkeypatch):
    """With the default root chunk (one chunk here) and with 64 pairs a chunk (the box's 240
    pairs in 4 chunks, each refined through every planned round)."""
    if chunk != "default":
        monkeypatch.setenv("LINKBENCH_ROOT_CHUNK", chunk)
    scene = SCENES[scene_key]()
    faces = len(scene.faces)
    chunks = len(root_chunks(faces))
    traces = {}
    for target in _fusing_targets():
        steps = _planned_steps(target, scene, config)
        if steps is not None:
            traces[":".join(target)] = steps
    if not traces:
        pytest.skip("no backend present fuses link creation")
    expected = link_creation_schedule(CAPACITIES, config.method)
    names = [name for name, _ in next(iter(traces.values()))]
    varying = ("root", "round", "push_down")
    assert [n for n in names if n not in varying] == [
        n for n in _names(expected.steps) if n not in varying]
    assert names.count("push_down") == config.push_down
    assert names.count("root") == chunks and names[1] == "root"
    assert len(set(traces.values())) == 1, traces


def test_the_fused_bounce_runs_its_steps_in_order_on_the_state_each_returns():
    from framework.flow.schedule import BOUNCE_STEPS, run_bounce

    class Steps:
        def __getattr__(self, name):
            return lambda state: [*state, name]

    assert run_bounce(Steps(), []) == list(BOUNCE_STEPS) == ["gather", "push", "local", "pull"]
