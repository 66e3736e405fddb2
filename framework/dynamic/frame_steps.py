"""The steps of one frame of a moving scene, run in ``framework.flow.schedule.frame_schedule``'s
order over one ``FrameState``: pose, upload, link creation, light, render, settle.

Each step reads what the steps before it left in the state and leaves its own result there;
``run_steps`` runs them by name and notes each in the state's trace, which becomes the frame's
``FrameResult.steps``. Settle re-runs link creation, light and render on the regrown plan when a
deferred link creation overflowed, and the trace shows those steps a second time.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable
from concurrent.futures import Future
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from framework.core.geometry import SceneGeometry
from framework.core.scene import Camera
from framework.core.stages import Backend, RenderOptions, Stage
from framework.core.timing import StageTimer
from framework.dynamic.animated import AnimatedScenario
from framework.flow.deferred import PendingCreation, start_link_creation
from framework.flow.pipeline import create_links
from framework.flow.schedule import Step
from framework.flow.transport import LightTransport, transport


def pose(scenario: AnimatedScenario, t: float) -> SceneGeometry:
    """The host geometry of the scene at time ``t`` (s): the pose and every table."""
    return SceneGeometry.build(scenario.animation.frame(t), scenario.config)


@dataclass
class FrameState:
    """One frame in the making.

    Attributes:
        backend, scenario, t, camera, mode, timer: what the frame runs on and how.
        posed: ``pose(scenario, t)`` already under way on a host thread, or None.
        on_posed: called once the light is issued (to pose the next frame meanwhile; a frame
            replayed as one graph calls it itself, once the graph is launched).
        rest: the rest scene's geometry where the frame is posed on the device, else None.
        geometry, poses, scene: the pose step's host geometry (or ``rest``) and poses, the
            upload step's scene. ``poses`` (a ``PoseTable``, ``Animation.poses(t)``) may come
            with the state, computed while the previous frame ran on the device; the pose step
            then takes it as it is.
        started: the link-creation step's LinkCreation or PendingCreation.
        light: the light step's LightTransport.
        read: the render step's wait for the (height, width, 3) uint8 pixels
            (``Backend.issue_display``'s ``read(out)``).
        out: the frame's own (height, width, 3) uint8 array for its pixels, made (and its pages
            touched) before the frames, or None for a new one.
        creation, pixels: the settled LinkCreation and pixels.
        again: settle found the plan overflowed and ran the work again.
        posed_at: ``perf_counter`` when the pose step ended.
        trace: the labels of the steps run, in order.
    """

    backend: Backend
    scenario: AnimatedScenario
    t: float
    camera: Camera
    mode: str
    timer: StageTimer
    posed: Future | None = None
    on_posed: Callable[[], Any] | None = None
    rest: SceneGeometry | None = None
    geometry: SceneGeometry | None = None
    poses: Any = None
    scene: Any = None
    started: Any = None
    light: LightTransport | None = None
    read: Callable[..., np.ndarray] | None = None
    out: np.ndarray | None = None
    creation: Any = None
    pixels: np.ndarray | None = None
    again: bool = False
    posed_at: float = 0.0
    trace: list[str] = field(default_factory=list)


def _pose(state: FrameState, step: Step) -> None:
    if state.rest is not None:
        state.geometry = state.rest
        if state.poses is None:
            state.poses = state.scenario.animation.poses(state.t)
    elif state.posed is not None:
        state.geometry = state.posed.result()
    else:
        state.geometry = pose(state.scenario, state.t)
    state.posed_at = time.perf_counter()


def _upload(state: FrameState, step: Step) -> None:
    with state.timer.measure(Stage.UPLOAD):
        if state.rest is not None:
            state.scene = state.backend.upload_posed(state.rest, state.poses)
        else:
            state.scene = state.backend.upload(state.geometry)


def _link_creation(state: FrameState, step: Step) -> None:
    """Issued without waiting for its counts where a plan allows it; run again after an
    overflow, it is the finished ``create_links`` on the regrown plan."""
    make = create_links if state.again else start_link_creation
    state.started = make(state.backend, state.geometry, state.timer, state.mode, state.scene)


def _light(state: FrameState, step: Step) -> None:
    created = state.started
    state.light = transport(state.backend, created.scene, created.tree, created.recoded,
                            step.size, state.timer, state.mode)
    if state.on_posed is not None and not state.again:
        state.on_posed()


def _render(state: FrameState, step: Step) -> None:
    created, settings = state.started, state.scenario.render
    with state.timer.measure(Stage.RENDER):
        state.read = state.backend.issue_display(created.scene, created.tree, state.light.light,
                                                 state.camera, RenderOptions(smooth=settings.smooth),
                                                 settings.exposure)


def _settle(state: FrameState, step: Step) -> None:
    state.pixels = state.read(state.out)
    started = state.started
    state.creation = started.settle() if isinstance(started, PendingCreation) else started
    if state.creation is not None:
        return
    state.again, state.scene = True, started.scene
    run_steps(state, (Step("link_creation"), Step("light", size=state.scenario.bounces),
                      Step("render")))
    state.creation, state.pixels = state.started, state.read(state.out)


_RUN: dict[str, Callable[[FrameState, Step], None]] = {
    "pose": _pose, "upload": _upload, "link_creation": _link_creation, "light": _light,
    "render": _render, "settle": _settle}


def run_steps(state: FrameState, steps: Iterable[Step]) -> None:
    """Runs ``steps`` (of ``frame_schedule``) on ``state`` in order, noting each in its trace."""
    for step in steps:
        state.trace.append(step.label())
        _RUN[step.name](state, step)
