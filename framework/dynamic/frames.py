"""One frame of a fully dynamic scene, timed: pose -> upload -> link creation -> light -> render
-> settle, the steps of ``framework.flow.schedule.frame_schedule`` (run by
``framework.dynamic.frame_steps``; each frame's result lists the steps it ran).

Every frame starts from the scene at time t and rebuilds everything (ALGORITHM.md section 8):
the host geometry (posed a frame ahead by ``run_frames``: on a host thread, or where the frames
are posed on the device only the groups' pose table, on the main thread while the device runs
the frame before), upload, links and
compact tree (``framework.flow.pipeline.create_links``), direct light and K bounces
(``framework.flow.transport.transport``), then the backend's ``render_display`` (render and
tone mapping). In fast mode, where a backend's plans allow it, link creation's counts are read
after the pixels (``framework.flow.deferred``), so that the frame waits on the device once; and
where the backend has frame graphs and poses on the device, the whole frame is one graph
replay (``framework.flow.frame_graph``), whose stages are then not timed apart. Stage times come
from the backend's clock through ``StageTimer``; the whole frame is also timed on the host
(``perf_counter`` after a synchronisation), which is what the frame rate is computed from.
"""

from __future__ import annotations

import dataclasses
import functools
import gc
import math
import time
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any

import numpy as np

from framework.core.errors import ConfigError
from framework.core.geometry import SceneGeometry
from framework.core.outputs import LinkCounts
from framework.core.poses import PoseTable
from framework.core.scene import Camera
from framework.core.stages import Backend, Stage, StageGroup
from framework.core.timing import StageTimer
from framework.dynamic.animated import AnimatedScenario
from framework.dynamic.frame_steps import FrameState, pose, run_steps
from framework.flow.frame_graph import FrameGraphs, Same
from framework.flow.schedule import frame_schedule

HOST_TIMING = "host_perf_counter"
PHASES = ("scene", "lc", "direct", "it", "render", "device", "frame")
#: Where a frame is posed (``device_posing``).
POSING = ("auto", "host", "device")
#: Whether a frame is one graph replay (``frame_graphs``).
FRAME_GRAPH = ("auto", "on", "off")
#: The phases a frame graph does not time apart.
_IN_GRAPH = ("lc", "direct", "it", "render")
_DIRECT = {str(Stage.DIRECT_LIGHT), str(Stage.INIT_LIGHT)}
_IT = {str(Stage.GATHER), str(Stage.PUSH), str(Stage.LOCAL), str(Stage.PULL),
       str(StageGroup.BOUNCE)}
_RENDER = {str(Stage.RENDER)}


def phase_of(stage: str) -> str:
    """The per-frame phase of a stage: ``direct`` (direct and initial light), ``it`` (the
    bounces), ``render``, or ``lc`` (upload and every link-creation stage or fused group)."""
    if stage in _DIRECT:
        return "direct"
    if stage in _IT:
        return "it"
    if stage in _RENDER:
        return "render"
    return "lc"


@dataclass
class FrameResult:
    """One timed frame.

    Attributes:
        index, t: frame number and animation time (s).
        stages: stage -> ms on the backend's clock (``timing`` names the clock), summed over
            the stage's calls (refinement rounds, bounces); ``calls`` counts them.
        phases: phase -> ms, for PHASES: ``scene`` (the pose step: host pose and geometry
            arrays, or the wait for them where posed ahead on a thread; posed on the device,
            the groups' pose table, near zero where it came ahead), ``lc``,
            ``direct``, ``it``, ``render`` (sums of their stages; NaN in a frame graph, which
            does not time them apart), ``device`` (the frame's device time: their sum, or the
            frame graph's from its launch to its pixels) and ``frame`` (host wall time of the
            whole frame, tone mapping included).
        counts: NP, NL of the frame.
        pixels: (height, width, 3) uint8 sRGB image.
        steps: the labels of the frame's steps (``framework.flow.schedule.frame_schedule``)
            in the order they ran; in a graph replay, those the graph was captured from.
    """

    index: int
    t: float
    stages: dict[str, float]
    calls: dict[str, int]
    phases: dict[str, float]
    timing: str
    counts: LinkCounts
    pixels: np.ndarray
    steps: tuple[str, ...] = ()


def frame_camera(scenario: AnimatedScenario) -> Camera:
    """The scene's camera at the scenario's render size."""
    return dataclasses.replace(scenario.scene.camera, width=scenario.render.width,
                               height=scenario.render.height)


def _phases(stages: dict[str, float]) -> dict[str, float]:
    totals = {name: 0.0 for name in _IN_GRAPH}
    for stage, ms in stages.items():
        totals[phase_of(stage)] += ms
    return {**totals, "device": sum(totals.values())}


def device_posing(backend: Backend, posing: str = "auto") -> bool:
    """Whether frames on ``backend`` are posed on its device: ``posing`` ``device``, or
    ``auto`` where the backend declares it (``capabilities.device_posing``); ``host`` never.

    Raises:
        ConfigError: ``posing`` is none of those, or ``device`` on a backend without it.
    """
    if posing not in POSING:
        raise ConfigError("frames", "posing", posing, f"one of {list(POSING)}")
    declared = backend.capabilities.device_posing
    if posing == "device" and not declared:
        raise ConfigError("frames", "posing", posing,
                          f"host or auto: {backend.name} declares no device posing")
    return posing != "host" and declared


def frame_graphs(backend: Backend, mode: str, posing: str = "auto",
                 graph: str = "auto") -> FrameGraphs | None:
    """The backend's frame graphs where each frame is to be one graph replay: ``graph`` ``on``,
    or ``auto`` where the frames are fast, posed on the device (``device_posing``) and the
    backend has them (``Backend.frame_graphs``); None for ``off`` or where ``auto`` finds one
    of those missing.

    Raises:
        ConfigError: ``graph`` is none of FRAME_GRAPH, or ``on`` where one of those is missing
            (the message names it); ``posing`` as ``device_posing`` raises.
    """
    if graph not in FRAME_GRAPH:
        raise ConfigError("frames", "frame_graph", graph, f"one of {list(FRAME_GRAPH)}")
    on_device = device_posing(backend, posing)
    if graph == "off":
        return None
    graphs = backend.frame_graphs()
    missing = ("fast mode" if mode != "fast" else
               "frames posed on the device" if not on_device else
               f"frame graphs, which {backend.name} on {backend.device} has not"
               if graphs is None else None)
    if missing is not None and graph == "on":
        raise ConfigError("frames", "frame_graph", graph, f"auto or off: it needs {missing}")
    return None if missing is not None else graphs


def render_frame(backend: Backend, scenario: AnimatedScenario, t: float, camera: Camera,
                 mode: str = "staged", timed: bool = True, posed: Future | None = None,
                 on_posed: Callable[[], Any] | None = None,
                 rest: SceneGeometry | None = None,
                 graphs: FrameGraphs | None = None,
                 poses: PoseTable | None = None, out: np.ndarray | None = None) -> FrameResult:
    """Builds, lights and renders the scene at time ``t`` (s) from scratch on ``backend``: the
    steps of ``frame_schedule`` (``framework.dynamic.frame_steps``), in order.

    Args:
        camera: the camera (``frame_camera`` unless overridden).
        mode: ``staged`` (every stage timed) or ``fast`` (a backend's fused paths).
        timed: False runs without stage marks (warm-up); ``stages`` is then empty.
        posed: ``pose(scenario, t)`` already under way (``run_frames`` poses a frame ahead);
            the ``scene`` phase is then the wait for it.
        on_posed: called once the light transport is issued, before the render, or in a graph
            replay once the graph is launched (to pose the next frame while the device renders
            and the host waits for the pixels: posed from the start of the frame, one stage of
            most Warp frames on an H100 took 1.6 to 3 ms longer, most likely while the pose's
            Python held the interpreter).
        rest: the rest scene's geometry, to pose the frame on the device
            (``Backend.upload_posed`` of the groups' poses, ``device_posing``); the ``scene``
            phase is then the host's pose table and ``upload`` the posing.
        graphs: the backend's frame graphs (``frame_graphs``), to run the frame as one replay.
        poses: with ``rest``, ``scenario.animation.poses(t)`` already computed (``run_frames``
            computes it while the device runs the frame before); the pose step takes it, and
            the ``scene`` phase is then near zero.
        out: the (height, width, 3) uint8 array the pixels go to (``frame_storage``), or None
            for a new one.
    """
    if graphs is not None:
        return _graphed_frame(backend, graphs, scenario, t, camera, mode, rest, poses, on_posed,
                              out)
    start = time.perf_counter()
    timer = StageTimer(backend.clock(), enabled=timed)
    state = FrameState(backend, scenario, float(t), camera, mode, timer, posed, on_posed, rest,
                       poses=poses, out=out)
    run_steps(state, frame_schedule(scenario.bounces))
    backend.synchronize()
    end = time.perf_counter()
    stages = timer.times() if timed else {}
    phases = {"scene": (state.posed_at - start) * 1e3, **_phases(stages),
              "frame": (end - start) * 1e3}
    return FrameResult(index=-1, t=float(t), stages=stages, calls=dict(timer.calls),
                       phases=phases, timing=timer.clock.method, counts=state.creation.counts,
                       pixels=state.pixels, steps=tuple(state.trace))


def _graphed_frame(backend: Backend, graphs: FrameGraphs, scenario: AnimatedScenario, t: float,
                   camera: Camera, mode: str, rest: SceneGeometry, poses: PoseTable | None,
                   on_posed: Callable[[], Any] | None, out: np.ndarray | None) -> FrameResult:
    """``render_frame`` as one graph replay of ``graphs`` (from the key's third use on: the
    first runs directly, the second is captured): the pose step on the host (taking ``poses``
    where they came ahead), then the steps from upload (posing from the poses of ``t``) to
    render and the copies of the pixels and the status to the host in the graph, then
    ``on_posed`` while the device runs them, then settle, the one wait. The stages are not timed
    apart; ``device`` is the device's time from the frame's start to its pixels. A replay that
    overflowed its plan forgets the graph and runs the frame again."""
    start = time.perf_counter()
    steps = frame_schedule(scenario.bounces)
    state = FrameState(backend, scenario, float(t), camera, mode,
                       StageTimer(backend.clock(), enabled=False), rest=rest, poses=poses,
                       out=out)
    run_steps(state, steps[:1])
    clock, settings = backend.clock(), scenario.render
    key = ("frame", Same(rest), state.poses.layout(), camera, settings.smooth,
           settings.exposure, scenario.bounces, mode)

    def issue() -> tuple[Any, Callable[..., np.ndarray]]:
        run_steps(state, steps[1:-1])
        return state.started, state.read

    begin = clock.mark()
    state.started, state.read = graphs.run(key, issue, state.poses)
    if len(state.trace) == 1:   # replayed: the graph holds the steps it was captured from
        state.trace += [step.label() for step in steps[1:-1]]
    end = clock.mark()
    if on_posed is not None:   # not the state's: the light step of a direct run would call it
        on_posed()
    run_steps(state, steps[-1:])
    if state.again:
        graphs.forget(key)
        end = clock.mark()
    backend.synchronize()
    finish = time.perf_counter()
    phases = {"scene": (state.posed_at - start) * 1e3, **{name: math.nan for name in _IN_GRAPH},
              "device": clock.elapsed_ms(begin, end), "frame": (finish - start) * 1e3}
    return FrameResult(index=-1, t=float(t), stages={}, calls={}, phases=phases,
                       timing=clock.method, counts=state.creation.counts, pixels=state.pixels,
                       steps=tuple(state.trace))


def prepare_ms(backend: Backend, scenario: AnimatedScenario) -> float:
    """Host ms of the backend's kernel build (JIT, program build) for the rest scene, so that
    it is reported apart and not counted in any frame."""
    geometry = SceneGeometry.build(scenario.scene, scenario.config)
    scene = backend.upload(geometry)
    backend.synchronize()
    start = time.perf_counter()
    backend.prepare(scene)
    backend.synchronize()
    return (time.perf_counter() - start) * 1e3


def frame_storage(frames: int, camera: Camera) -> np.ndarray:
    """(frames, height, width, 3) uint8 for the pixels of ``frames`` frames through ``camera``,
    every page written once (zeros) so that the frames writing into it fault in none."""
    storage = np.empty((frames, camera.height, camera.width, 3), dtype=np.uint8)
    storage.fill(0)
    return storage


def run_frames(backend: Backend, scenario: AnimatedScenario, frames: int, camera: Camera,
               mode: str = "staged", warmup: int = 1,
               on_frame: Callable[[FrameResult], Any] | None = None,
               pose_ahead: bool = True, posing: str = "auto",
               frame_graph: str = "auto") -> list[FrameResult]:
    """``warmup`` untimed frames at t = 0, then ``frames`` timed frames over one loop.

    Args:
        on_frame: called after every timed frame (e.g. to advance a progress bar).
        pose_ahead: pose frame n + 1 while frame n runs on the device (from ``render_frame``'s
            ``on_posed``), as a renderer overlaps a frame's host work with the previous frame:
            posed on the host, its geometry on a host thread (frame 0's from the start);
            posed on the device, its pose table (``Animation.poses``) on the main thread,
            which would otherwise only wait for the pixels (frame 0's before the timed frames,
            as the last warm-up frame would in a running renderer: in frame 0's own pose step,
            that step took 0.25 ms of Warp's and OpenCL's first frames on an H100 and
            0.6-2.1 ms of Torch's, whose first frames were the worst of their runs).
            False poses each frame in its own pose step. The frames are the same either way.
        posing: ``auto``, ``host`` or ``device`` (``device_posing``): posed on the device, a
            frame needs no host geometry, only the groups' pose table.
        frame_graph: ``auto``, ``on`` or ``off`` (``frame_graphs``): each frame one graph
            replay, its stages not timed apart (the warm-up frames capture it).

    The timed frames write their pixels into one array made before them (``frame_storage``),
    its pages touched, so that no frame pays for new host memory, as a renderer keeps its frame
    buffers (copying a 512 x 512 frame's pixels into a new array took about 0.6 ms of a Warp
    frame of 1.5 ms in a profile on an H200's host, more than the device's 0.54 ms).

    The timed frames run with the objects made before them frozen (``gc.freeze``, undone at
    the end): a full collection over every object the libraries and the warm-up made can take
    milliseconds (one frame of a 1.2 ms Warp run on an H100 once took 6.5 ms in its host pose
    step, most likely such a collection); frozen, the collector visits only the frames' objects.

    Raises:
        ValueError: ``frames`` < 1 or ``warmup`` < 0.
        ConfigError: ``posing`` or ``frame_graph`` is not allowed (``device_posing``,
            ``frame_graphs``).
    """
    if isinstance(warmup, bool) or not isinstance(warmup, int) or warmup < 0:
        raise ValueError(f"warmup: got {warmup!r}, expected an integer >= 0")
    times = [float(t) for t in scenario.animation.times(frames)]
    rest, graphs = None, frame_graphs(backend, mode, posing, frame_graph)
    if device_posing(backend, posing):
        rest = SceneGeometry.build(scenario.scene, scenario.config)
    for _ in range(warmup):
        render_frame(backend, scenario, 0.0, camera, mode, timed=False, rest=rest, graphs=graphs)
    storage = frame_storage(len(times), camera)
    gc.collect()
    gc.freeze()
    try:
        return _timed_frames(backend, scenario, times, camera, mode, on_frame, pose_ahead, rest,
                             graphs, storage)
    finally:
        gc.unfreeze()


def _timed_frames(backend: Backend, scenario: AnimatedScenario, times: list[float],
                  camera: Camera, mode: str, on_frame: Callable[[FrameResult], Any] | None,
                  pose_ahead: bool, rest: SceneGeometry | None,
                  graphs: FrameGraphs | None, storage: np.ndarray) -> list[FrameResult]:
    """``run_frames``' timed frames at ``times``, their pixels in ``storage`` (one
    ``frame_storage`` row each); with ``pose_ahead``, each frame's ``on_posed`` poses the next:
    its geometry on the pose thread (``posed``), or where ``rest`` is given (posed on the
    device) its pose table, inline (``tables``)."""
    results = []
    with ThreadPoolExecutor(max_workers=1, thread_name_prefix="pose") as poser:
        posed: dict[int, Future] = {}
        tables: dict[int, PoseTable] = {}

        def pose_early(index: int) -> None:
            if not pose_ahead or index >= len(times):
                return
            if rest is not None:
                tables[index] = scenario.animation.poses(times[index])
            else:
                posed[index] = poser.submit(pose, scenario, times[index])

        pose_early(0)
        for index, t in enumerate(times):
            result = render_frame(backend, scenario, t, camera, mode, posed=posed.pop(index, None),
                                  on_posed=functools.partial(pose_early, index + 1), rest=rest,
                                  graphs=graphs, poses=tables.pop(index, None),
                                  out=storage[index])
            result.index = index
            results.append(result)
            if on_frame is not None:
                on_frame(result)
    return results
