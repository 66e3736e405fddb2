"""The frame of a moving scene is the framework's schedule: every backend's frames run the steps
of ``frame_schedule`` in its order, staged or fast, posed on the host or on the device."""

from __future__ import annotations

import dataclasses

import pytest

from framework.core.config import LinkConfig
from framework.core.geometry import SceneGeometry
from framework.core.registry import create_backend
from framework.dynamic import frame_steps
from framework.dynamic.frames import device_posing, frame_camera, render_frame
from framework.flow.schedule import FRAME_STEPS, frame_schedule
from framework.harness.sweep.animation_file import load_animated_scenario
from tests.conftest import ROOT

SCHEDULE = ("pose", "upload", "link_creation", "light(2)", "render", "settle")


def _scenario(method: str):
    loaded = load_animated_scenario(ROOT / "scenarios" / "dynamic.yaml", frames=2)
    return dataclasses.replace(loaded, bounces=2, config=LinkConfig(16, 1 / 16, method),
                               render=dataclasses.replace(loaded.render, width=8, height=6))


def test_the_schedule_names_every_step_once_in_order():
    assert tuple(s.label() for s in frame_schedule(2)) == SCHEDULE
    assert [s.name for s in frame_schedule(0)] == list(FRAME_STEPS)
    assert set(frame_steps._RUN) == set(FRAME_STEPS)
    for wrong in (-1, 1.5, True):
        with pytest.raises(ValueError, match="bounces"):
            frame_schedule(wrong)


@pytest.mark.parametrize("method", ["ar", "iv"])
def test_every_backend_runs_the_frame_schedule(backend_device, method):
    name, device = backend_device
    backend = create_backend(name, device)
    scenario = _scenario(method)
    camera = frame_camera(scenario)
    rest = SceneGeometry.build(scenario.scene, scenario.config)
    posings = [None, rest] if device_posing(backend) else [None]
    for mode in ("staged", "fast", "fast"):
        for posed in posings:
            frame = render_frame(backend, scenario, 0.25, camera, mode, rest=posed)
            assert frame.steps == SCHEDULE, (mode, posed is not None)
            assert frame.counts.num_links > 0
