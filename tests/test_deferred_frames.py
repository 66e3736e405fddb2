"""Frames whose link-creation status is read with their pixels (``framework.flow.deferred``):
Warp's and OpenCL's plans issue apart from their status, the frames come out as those of the
staged flow, and a frame whose replay overflows its plan runs again on a regrown one.

Each backend's cases are skipped where it is not installed or has no usable device.
"""

from __future__ import annotations

import dataclasses
import importlib

import numpy as np
import pytest

from framework.core.config import LinkConfig
from framework.core.errors import BackendUnavailableError, UnknownBackendError
from framework.core.geometry import SceneGeometry
from framework.core.registry import create_backend
from framework.core.stages import StageGroup
from framework.dynamic.frames import frame_camera, render_frame, run_frames
from framework.flow import deferred
from framework.flow.capacity import CapacityPlan
from framework.flow.pipeline import LinkCreation, untimed
from framework.harness.sweep.animation_file import load_animated_scenario
from tests.conftest import ROOT
from tests.devices import usable


def _deferring() -> list:
    """(backend class, device) of every usable device of the backends whose link-creation
    plans are issued apart from their status (each a skipped case where it cannot run)."""
    cases = []
    for module, name in (("backends.warp", "WarpBackend"), ("backends.opencl", "OpenCLBackend")):
        try:
            cls = getattr(importlib.import_module(module), name)
        except ImportError as error:
            cases.append(pytest.param(None, None, marks=pytest.mark.skip(str(error)),
                                      id=module.split(".")[-1]))
            continue
        cases += [pytest.param(cls, device, id=f"{cls.name}-{device}") for device in usable(cls)]
    return cases


DEVICES = _deferring()
CONFIG = LinkConfig(16, 1 / 64, "ar")


def _scenario(bounces: int = 2):
    loaded = load_animated_scenario(ROOT / "scenarios" / "dynamic.yaml", frames=4)
    return dataclasses.replace(loaded, bounces=bounces, config=CONFIG,
                               render=dataclasses.replace(loaded.render, width=12, height=8))


def _settles(monkeypatch) -> list:
    """Records what every PendingCreation.settle returns."""
    settled, settle = [], deferred.PendingCreation.settle

    def recording(self):
        settled.append(settle(self))
        return settled[-1]

    monkeypatch.setattr(deferred.PendingCreation, "settle", recording)
    return settled


@pytest.mark.parametrize("cls, device", DEVICES)
@pytest.mark.parametrize("method", ["ar", "iv"])
def test_fast_frames_read_their_counts_after_the_pixels_and_match_the_staged_ones(
        monkeypatch, method, cls, device):
    """After the warm-up has planned link creation, every fast frame is issued without waiting
    for its counts and settles after its pixels; counts and pixels are the staged frames'."""
    scenario = dataclasses.replace(_scenario(), config=dataclasses.replace(CONFIG, method=method))
    camera = frame_camera(scenario)
    settled = _settles(monkeypatch)
    fast = run_frames(cls(device), scenario, 4, camera, "fast", warmup=1)
    assert len(settled) == 4 and all(isinstance(c, LinkCreation) for c in settled)
    staged = run_frames(cls(device), scenario, 4, camera, "staged", warmup=0)
    for a, b in zip(fast, staged):
        assert a.counts.num_patches == b.counts.num_patches
        assert a.counts.num_links == b.counts.num_links
        assert a.counts.rounds == b.counts.rounds
        np.testing.assert_array_equal(a.pixels, b.pixels)


@pytest.mark.parametrize("cls, device", DEVICES)
@pytest.mark.parametrize("method", ["ar", "iv"])
def test_fast_frames_in_the_sparse_storage_match_the_staged_ones(method, cls, device):
    """The sparse light storage's fast frames are the staged ones too (OpenCL makes a sparse
    layout on the host from the recoded links' counts, so its link creation is read in line
    there)."""
    config = dataclasses.replace(CONFIG, method=method, storage="sparse")
    scenario = dataclasses.replace(_scenario(), config=config)
    camera = frame_camera(scenario)
    fast = run_frames(cls(device), scenario, 4, camera, "fast", warmup=1)
    staged = run_frames(cls(device), scenario, 4, camera, "staged", warmup=0)
    for a, b in zip(fast, staged):
        assert a.counts.num_patches == b.counts.num_patches
        assert a.counts.num_links == b.counts.num_links
        np.testing.assert_array_equal(a.pixels, b.pixels)


@pytest.mark.parametrize("cls, device", DEVICES)
def test_a_frame_that_overflows_its_plan_runs_again_on_a_regrown_one(monkeypatch, cls, device):
    """A deferred frame whose replay overflows settles to None; the plan is regrown and the
    frame runs again: its counts and pixels are the staged frame's."""
    scenario = _scenario()
    camera = frame_camera(scenario)
    backend = cls(device)
    render_frame(backend, scenario, 0.0, camera, "fast", timed=False)  # observes and plans
    path = backend.fused(StageGroup.LINK_CREATION)
    scene = backend.upload(SceneGeometry.build(scenario.animation.frame(0.5), scenario.config))
    key, plan = path.key(scene), path.cached(scene)
    small = CapacityPlan(rounds=plan.capacities.rounds[:2], links=64, pushed=(64, 64),
                         patches=16, kept=64)
    path.cache.put(key, path.build(scene, small))
    del scene
    settled = _settles(monkeypatch)
    frame = render_frame(backend, scenario, 0.5, camera, "fast")
    assert settled == [None], "the small plan should overflow"
    assert path.regrowths + path.rebuilds >= 1
    assert frame.steps == ("pose", "upload", "link_creation", "light(2)", "render", "settle",
                           "link_creation", "light(2)", "render")
    staged = render_frame(cls(device), scenario, 0.5, camera, "staged")
    assert frame.counts.num_patches == staged.counts.num_patches
    assert frame.counts.num_links == staged.counts.num_links
    np.testing.assert_array_equal(frame.pixels, staged.pixels)


@pytest.mark.parametrize("name", ["reference", "torch"])
def test_backends_without_deferred_plans_finish_link_creation_in_line(name):
    """``start_link_creation`` returns the finished LinkCreation where the backend's plans have
    no ``issue`` (or in staged mode)."""
    try:
        backend = create_backend(name, "cpu")
    except (BackendUnavailableError, UnknownBackendError) as error:  # an optional backend
        pytest.skip(f"{name} on cpu: {error}")
    geometry = SceneGeometry.build(_scenario().animation.frame(0.0), CONFIG)
    for mode in ("fast", "fast", "staged"):
        started = deferred.start_link_creation(backend, geometry, untimed(backend), mode)
        assert isinstance(started, LinkCreation)
