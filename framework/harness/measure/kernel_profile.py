"""Where a backend's time goes: kernel times per phase of one fast-mode frame (``linkbench
profile``).

Phases: ``lc`` (one run of the link-creation plan, its steps issued directly with
``ScheduledPlan.record`` so that each kernel is timed, where the fast path replays the same
launches as a graph; a backend whose plan is not the framework's schedule is profiled on its
fast call), ``direct`` (direct light and init light), ``bounce`` (one bounce's four
stages) and ``render`` (render and tone map). For each phase the profile holds the host wall
time of the fast call (median of ``reps``, each after a synchronisation), the kernels' summed
device time and their count, and the costliest kernels. Kernel times come from the backend's
``kernel_times`` hook (torch.profiler's CUDA activity, Warp's activity timing, OpenCL profiling
events); a backend without it lists no kernels, and its phases keep their wall times.

Cases: ``fast`` is the canonical box at 256 bins, A_min 1/1024, AR (Table 1's largest), drawn at
512 x 512; ``dynamic`` is the shipped ``dynamic`` scenario at t = 0.4 s (64 bins, A_min 1/512,
two push-downs, 512 x 512 pixels).
"""

from __future__ import annotations

import dataclasses
import statistics
import time
from collections import defaultdict
from collections.abc import Callable
from typing import Any

from framework.core.config import LinkConfig
from framework.core.errors import ConfigError
from framework.core.geometry import SceneGeometry
from framework.core.registry import create_backend
from framework.core.scene import Camera, load_scene
from framework.core.stages import Backend, RenderOptions, StageGroup
from framework.dynamic.frames import frame_camera
from framework.flow.capacity import PlannedPath
from framework.flow.pipeline import create_links, untimed
from framework.flow.schedule import ScheduledPlan
from framework.harness.sweep.animation_file import load_animated_scenario
from framework.harness.sweep.scenario import shipped_scenarios, shipped_scenes

CASES = ("fast", "dynamic")
PHASES = ("lc", "direct", "bounce", "render")
REPS = 10
TOP = 12
NAME_CHARACTERS = 90  # kernel names are cut here (Torch's can run to hundreds)
DYNAMIC_TIME_S = 0.4
SIZE = 512  # the fast case's image, width and height


def case_setup(case: str) -> tuple[SceneGeometry, Camera]:
    """The host geometry and the camera of a case (``CASES``).

    Raises:
        ConfigError: ``case`` is not one of ``CASES``.
    """
    if case == "fast":
        scene = load_scene(shipped_scenes()["cornell_box"])
        camera = dataclasses.replace(scene.camera, width=SIZE, height=SIZE)
        return SceneGeometry.build(scene, LinkConfig(256, 1 / 1024, "ar")), camera
    if case == "dynamic":
        scenario = load_animated_scenario(shipped_scenarios()["dynamic"])
        geometry = SceneGeometry.build(scenario.animation.frame(DYNAMIC_TIME_S), scenario.config)
        return geometry, frame_camera(scenario)
    raise ConfigError("command line", "--case", case, " or ".join(CASES))


def wall_ms(backend: Backend, call: Callable[[], Any], reps: int = REPS) -> float:
    """Median host ms of ``call()`` followed by ``backend.synchronize()``, over ``reps`` calls
    after one untimed call."""
    call()
    backend.synchronize()
    times = []
    for _ in range(reps):
        start = time.perf_counter()
        call()
        backend.synchronize()
        times.append((time.perf_counter() - start) * 1e3)
    return statistics.median(times)


def kernels_of(backend: Backend, call: Callable[[], Any]) -> list[tuple[str, float]]:
    """(kernel name, device ms) of each kernel that ``call()`` launches, from the backend's
    ``kernel_times`` (empty where it cannot time its kernels)."""
    with backend.kernel_times() as times:
        call()
    backend.synchronize()
    return list(times)


def summarise(wall: float, rows: list[tuple[str, float]], top: int = TOP) -> dict:
    """One phase's record: ``wall_ms``, ``kernel_ms`` (summed device ms), ``kernels`` (launches)
    and ``top``, the ``top`` costliest kernel names with their calls and summed ms."""
    by_name: dict[str, list[float]] = defaultdict(list)
    for name, ms in rows:
        by_name[name[:NAME_CHARACTERS]].append(ms)
    costliest = sorted(by_name.items(), key=lambda item: -sum(item[1]))
    return {"wall_ms": wall, "kernel_ms": sum(ms for _, ms in rows), "kernels": len(rows),
            "top": [{"name": name, "calls": len(ms), "ms": sum(ms)}
                    for name, ms in costliest[:top]]}


def plan_steps(backend: Backend, scene: Any) -> Callable[[], None] | None:
    """The steps of the link-creation plan cached for ``scene``, issued directly through its
    lowering (``ScheduledPlan.record``: the same call on every backend, since the schedule is
    the framework's), or None where the backend keeps no such plan."""
    path = backend.fused(StageGroup.LINK_CREATION)
    plan = path.cached(scene) if isinstance(path, PlannedPath) else None
    return plan.record if isinstance(plan, ScheduledPlan) else None


def profile(backend_name: str, device: str, case: str, reps: int = REPS) -> dict:
    """The kernel profile of one fast-mode frame of ``case`` on a backend's device.

    Returns:
        ``backend``, ``device`` (the device's name), ``case``, ``NP``, ``NL``,
        ``lc_kernels_of`` (``plan steps`` issued directly, or the ``fast call`` itself where the
        backend's cached plan is not the framework's schedule) and ``phases``: per phase of
        ``PHASES``, ``summarise``'s record.

    Raises:
        ConfigError: an unknown case.
        BackendUnavailableError, DeviceUnusableError: as ``create_backend``.
    """
    geometry, camera = case_setup(case)
    backend = create_backend(backend_name, device)
    timer = untimed(backend)
    creation = create_links(backend, geometry, timer, "fast")
    scene = creation.scene

    def lc() -> None:
        create_links(backend, geometry, timer, "fast", scene)

    lc()  # the second call plans where the first observed
    walls = {"lc": wall_ms(backend, lc, reps)}
    steps = plan_steps(backend, scene)
    rows = {"lc": kernels_of(backend, steps or lc)}
    creation = create_links(backend, geometry, timer, "fast", scene)  # the plan's own results
    light_walls, light_rows = _light_phases(backend, scene, creation, camera, reps)
    walls.update(light_walls)
    rows.update(light_rows)
    return {"backend": backend_name, "device": backend.device, "case": case,
            "NP": creation.counts.num_patches, "NL": creation.counts.num_links,
            "lc_kernels_of": "plan steps" if steps else "fast call",
            "phases": {phase: summarise(walls[phase], rows[phase]) for phase in PHASES}}


def _light_phases(backend: Backend, scene: Any, creation: Any, camera: Camera,
                  reps: int) -> tuple[dict[str, float], dict[str, list[tuple[str, float]]]]:
    """Wall ms and kernel rows of the direct, bounce and render phases on a link creation's
    tree and recoded links (a wall time of NaN where the backend has no fused bounce)."""
    tree, recoded = creation.tree, creation.recoded

    def direct() -> Any:
        return backend.init_light(scene, tree, backend.direct_light(scene, tree))

    walls = {"direct": wall_ms(backend, direct, reps)}
    rows = {"direct": kernels_of(backend, direct)}
    bounce = backend.fused(StageGroup.BOUNCE)
    state = {"light": direct()}

    def fused_bounce() -> None:
        state["light"] = bounce(scene, tree, recoded, state["light"])

    walls["bounce"] = wall_ms(backend, fused_bounce, reps) if bounce else float("nan")
    rows["bounce"] = _bounce_kernels(backend, scene, tree, recoded)

    def render() -> None:
        backend.render_display(scene, tree, state["light"], camera, RenderOptions(smooth=True))

    walls["render"] = wall_ms(backend, render, reps)
    rows["render"] = kernels_of(backend, render)
    return walls, rows


def _bounce_kernels(backend: Backend, scene: Any, tree: Any,
                    recoded: Any) -> list[tuple[str, float]]:
    """The kernels of one bounce's four stages (gather, push, local, pull), issued one by one
    on a fresh initial light state, so that each kernel is timed."""
    irradiance = backend.direct_light(scene, tree)
    light = backend.init_light(scene, tree, irradiance)

    def stages() -> None:
        state = backend.gather(scene, recoded, light)
        state = backend.push(scene, tree, state)
        state = backend.local(scene, tree, state, irradiance)
        backend.pull(scene, tree, state)

    backend.synchronize()
    return kernels_of(backend, stages)
