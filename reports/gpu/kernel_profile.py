"""Where a backend's time goes: kernel times per phase of one fast-mode frame.

    python reports/gpu/kernel_profile.py BACKEND DEVICE [--case fast|dynamic] [--out FILE.json]

Phases: ``lc`` (one replay of the link-creation plan, its launches issued directly so that
each kernel is timed; on CUDA the fast path replays the same launches as a graph), ``direct``
(direct light and init light), ``bounce`` (one bounce's four stages) and ``render``
(render and tone map). For each phase it prints the host wall time of the fast call
(median of REPS, after a synchronisation), the kernels' summed device time and their count,
and the costliest kernels. Kernel times come from each backend's own profiler: torch.profiler
(CUDA activity), Warp's ``wp.timing_begin`` and OpenCL profiling events.

Cases: ``fast`` is the canonical box at 256 bins, A_min 1/1024, AR (Table 1's largest);
``dynamic`` is ``scenarios/dynamic.yaml`` at t = 0.4 s (64 bins, A_min 1/512, two push-downs,
512 x 512 pixels).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import statistics
import sys
import time
from collections import defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from framework.core.config import LinkConfig  # noqa: E402
from framework.core.geometry import SceneGeometry  # noqa: E402
from framework.core.registry import create_backend  # noqa: E402
from framework.core.scene import load_scene  # noqa: E402
from framework.core.stages import RenderOptions, StageGroup  # noqa: E402
from framework.dynamic.frames import frame_camera  # noqa: E402
from framework.flow.pipeline import create_links, untimed  # noqa: E402
from framework.harness.sweep.animation_file import load_animated_scenario  # noqa: E402

REPS = 10
TOP = 12


class Kernels:
    """Collects (kernel name, device ms) of what runs inside ``with kernels.phase(name)``."""

    def __init__(self, backend_name: str, backend):
        self.name = backend_name
        self.backend = backend
        self.rows: dict[str, list[tuple[str, float]]] = {}

    @contextlib.contextmanager
    def phase(self, phase: str):
        rows: list[tuple[str, float]] = []
        recorder = {"torch": self._torch, "warp": self._warp, "opencl": self._opencl}
        with recorder.get(self.name, self._none)(rows):
            yield
            self.backend.synchronize()
        self.rows[phase] = rows

    @contextlib.contextmanager
    def _none(self, rows):
        yield

    @contextlib.contextmanager
    def _torch(self, rows):
        import torch
        from torch.profiler import ProfilerActivity, profile
        if self.backend.torch_device.type != "cuda":
            yield
            return
        with profile(activities=[ProfilerActivity.CUDA]) as prof:
            yield
            torch.cuda.synchronize()
        for event in prof.events():
            if str(event.device_type).endswith("CUDA"):
                rows.append((event.name, event.time_range.elapsed_us() / 1e3))

    @contextlib.contextmanager
    def _warp(self, rows):
        import warp as wp
        if not wp.get_device(self.backend.device).is_cuda:
            yield
            return
        wp.timing_begin(cuda_filter=wp.TIMING_KERNEL | wp.TIMING_MEMCPY | wp.TIMING_MEMSET)
        try:
            yield
        finally:
            for result in wp.timing_end():
                rows.append((result.name, float(result.elapsed)))

    @contextlib.contextmanager
    def _opencl(self, rows):
        runtime = self.backend.runtime
        events = runtime.launched = []
        try:
            yield
        finally:
            runtime.launched = None
            for name, event in events:
                event.wait()
                rows.append((name, (event.profile.end - event.profile.start) * 1e-6))


def wall_ms(backend, call, reps: int | None = None) -> float:
    """Median host ms of ``call()`` followed by a synchronisation (after one warm call), over
    ``reps`` calls (REPS by default)."""
    reps = REPS if reps is None else reps
    call()
    backend.synchronize()
    times = []
    for _ in range(reps):
        start = time.perf_counter()
        call()
        backend.synchronize()
        times.append((time.perf_counter() - start) * 1e3)
    return statistics.median(times)


def case_setup(case: str):
    """(geometry, camera or None, bounces) of a case."""
    if case == "fast":
        scene = load_scene(ROOT / "scenarios/scenes/cornell_box.yaml")
        return SceneGeometry.build(scene, LinkConfig(256, 1 / 1024, "ar")), frame_camera_of(scene)
    scenario = load_animated_scenario(ROOT / "scenarios/dynamic.yaml")
    geometry = SceneGeometry.build(scenario.animation.frame(0.4), scenario.config)
    return geometry, frame_camera(scenario)


def frame_camera_of(scene):
    import dataclasses
    return dataclasses.replace(scene.camera, width=512, height=512)


def latest_plan(backend):
    path = backend.fused(StageGroup.LINK_CREATION)
    return next(reversed(path.cache.plans.values()))


def record_plan(plan) -> None:
    """Issues the plan's steps directly through its lowering (not as its graph): the same
    call on every backend, since the schedule is the framework's."""
    plan.record()


def profile(backend_name: str, device: str, case: str) -> dict:
    backend = create_backend(backend_name, device)
    geometry, camera = case_setup(case)
    timer = untimed(backend)
    creation = create_links(backend, geometry, timer, "fast")
    create_links(backend, geometry, timer, "fast", creation.scene)
    backend.synchronize()
    scene, tree, recoded = creation.scene, creation.tree, creation.recoded
    kernels = Kernels(backend_name, backend)
    out = {"backend": backend_name, "device": device, "case": case,
           "NP": creation.counts.num_patches, "NL": creation.counts.num_links, "phases": {}}

    def lc():
        create_links(backend, geometry, timer, "fast", scene)

    walls = {"lc": wall_ms(backend, lc)}
    with kernels.phase("lc"):
        record_plan(latest_plan(backend))
    creation = create_links(backend, geometry, timer, "fast", scene)
    tree, recoded = creation.tree, creation.recoded

    def direct():
        return backend.init_light(scene, tree, backend.direct_light(scene, tree))

    walls["direct"] = wall_ms(backend, direct)
    with kernels.phase("direct"):
        direct()
    bounce = backend.fused(StageGroup.BOUNCE)
    state = {"light": direct()}

    def fused_bounce():
        state["light"] = bounce(scene, tree, recoded, state["light"])

    walls["bounce"] = wall_ms(backend, fused_bounce) if bounce else float("nan")
    irradiance = backend.direct_light(scene, tree)
    light = backend.init_light(scene, tree, irradiance)
    with kernels.phase("bounce"):
        light = backend.gather(scene, recoded, light)
        light = backend.push(scene, tree, light)
        light = backend.local(scene, tree, light, irradiance)
        backend.pull(scene, tree, light)
    options = RenderOptions(smooth=True)

    def render():
        backend.render_display(scene, tree, state["light"], camera, options, 1.0)

    walls["render"] = wall_ms(backend, render)
    with kernels.phase("render"):
        render()
    for phase, rows in kernels.rows.items():
        out["phases"][phase] = summarise(walls[phase], rows)
    out["captures"] = {"bounce": capture_counts(bounce)}
    return out


def capture_counts(path) -> dict | None:
    """How often a fused path ran directly, captured and replayed (its ``SecondUse``), if it
    keeps captures: Warp's and Torch's ``graphs.uses``, OpenCL's ``uses``."""
    uses = getattr(getattr(path, "graphs", None), "uses", None) or getattr(path, "uses", None)
    if uses is None:
        return None
    return {"direct": uses.direct, "captured": uses.captured, "replayed": uses.replayed}


def summarise(wall: float, rows: list[tuple[str, float]]) -> dict:
    by_name: dict[str, list[float]] = defaultdict(list)
    for name, ms in rows:
        by_name[name[:90]].append(ms)
    top = sorted(by_name.items(), key=lambda item: -sum(item[1]))
    return {"wall_ms": wall, "kernel_ms": sum(ms for _, ms in rows), "kernels": len(rows),
            "top": [{"name": name, "calls": len(ms), "ms": sum(ms)} for name, ms in top[:TOP]]}


def print_table(result: dict) -> None:
    print(f"== {result['backend']} {result['device']} case={result['case']} "
          f"NP={result['NP']} NL={result['NL']}")
    for phase, row in result["phases"].items():
        print(f"-- {phase}: wall {row['wall_ms']:.3f} ms (fast call), kernels "
              f"{row['kernel_ms']:.3f} ms in {row['kernels']} launches")
        for item in row["top"]:
            print(f"   {item['ms']:8.3f} ms {item['calls']:5d}x  {item['name']}")
    for path, counts in result.get("captures", {}).items():
        print(f"-- {path} captures: {counts}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("backend")
    parser.add_argument("device")
    parser.add_argument("--case", choices=("fast", "dynamic"), default="fast")
    parser.add_argument("--out", type=Path)
    args = parser.parse_args()
    result = profile(args.backend, args.device, args.case)
    print_table(result)
    if args.out:
        args.out.write_text(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
