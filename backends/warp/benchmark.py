"""Per-stage and fused timings of the Warp backend on the canonical box.

    python -m backends.warp.benchmark [--device cuda:0] [--bins 256] [--amin 1/1024]
        [--methods ar,iv] [--repeats 10] [--bounces 3] [--reference] [--out results.json]

For each method: the module load (JIT) time apart, then ``repeats`` timed runs after one
untimed warm-up run of each mode: staged link creation per stage (Table 2's rows), the fused
LINK_REFINEMENT (graph replay on CUDA), the same plan's launches issued from Python without
the graph, the fused LINK_CREATION, and the light half (direct light, init, bounces; IT1..ITK).
Medians in ms, with the device's clock (CUDA events on CUDA). ``--reference`` also times the
NumPy reference's link creation once, in the same process. Writes JSON to ``--out`` and prints a
table last.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

import numpy as np

from backends.warp import WarpBackend
from framework.core.config import LinkConfig, parse_amin
from framework.core.geometry import SceneGeometry
from framework.core.registry import create_backend
from framework.core.scene import load_scene
from framework.core.stages import StageGroup
from framework.core.timing import StageTimer
from framework.flow.pipeline import create_links
from framework.flow.transport import transport

BOX = Path(__file__).resolve().parents[2] / "scenarios" / "scenes" / "cornell_box.yaml"


def _median_rows(samples: list[dict[str, float]]) -> dict[str, float]:
    names = list(dict.fromkeys(name for sample in samples for name in sample))
    return {name: statistics.median(s.get(name, 0.0) for s in samples) for name in names}


def _timed(backend: WarpBackend, run) -> dict[str, float]:
    timer = StageTimer(backend.clock())
    run(timer)
    return timer.times()


def _time_call(backend: WarpBackend, call, repeats: int) -> float:
    """Median ms of ``call()`` between two clock marks, after one untimed call."""
    call()
    clock = backend.clock()
    times = []
    for _ in range(repeats):
        start = clock.mark()
        call()
        times.append(clock.elapsed_ms(start, clock.mark()))
    return statistics.median(times)


def bench_method(backend: WarpBackend, config: LinkConfig, repeats: int, bounces: int,
                 reference: bool) -> dict:
    """Every measurement for one configuration on ``backend``'s device."""
    geometry = SceneGeometry.build(load_scene(BOX), config)
    scene = backend.upload(geometry)
    result: dict = {"config": config.label()}
    staged = lambda timer: create_links(backend, geometry, timer, "staged", scene)
    fast = lambda timer: create_links(backend, geometry, timer, "fast", scene)
    for name, run in (("staged", staged), ("fast", fast)):
        creation = run(StageTimer(backend.clock(), enabled=False))
        backend.reset_peak_memory()
        result[name] = _median_rows([_timed(backend, run) for _ in range(repeats)])
        result[name]["total"] = sum(result[name].values())
        result[f"{name}_peak_bytes"] = backend.peak_memory_bytes()
    result["counts"] = vars(creation.counts)
    refinement = backend.fused(StageGroup.LINK_REFINEMENT)
    result["fused_refinement_ms"] = _time_call(backend, lambda: refinement(scene), repeats)
    plan = refinement.cache.get(next(reversed(refinement.cache.plans)))
    result["refinement_launched_from_python_ms"] = _time_call(
        backend, lambda: (plan.record(), plan.status.numpy()), repeats)
    result["light"] = _light(backend, creation, bounces, repeats)
    if reference:
        ref = create_backend("reference", "cpu")
        start = time.perf_counter()
        create_links(ref, geometry, StageTimer(ref.clock(), enabled=False))
        result["reference_link_creation_ms"] = (time.perf_counter() - start) * 1e3
    return result


def _light(backend: WarpBackend, creation, bounces: int, repeats: int) -> dict[str, float]:
    """Staged light stages and IT1..ITK, then the fast mode's (fused bounce) rows, prefixed."""
    result = {}
    for mode in ("staged", "fast"):
        rows = []
        for index in range(repeats + 1):
            timer = StageTimer(backend.clock())
            run = transport(backend, creation.scene, creation.tree, creation.recoded, bounces,
                            timer, mode)
            if index:
                rows.append({**timer.times(), **run.iteration_ms()})
        prefix = "" if mode == "staged" else "fast "
        result.update({prefix + name: ms for name, ms in _median_rows(rows).items()})
    return result


def _table(device: str, load_s: float, results: list[dict]) -> str:
    lines = [f"warp on {device}; module load {load_s * 1e3:.0f} ms; medians in ms"]
    for r in results:
        lines.append(f"\n{r['config']}: NP {r['counts']['num_patches']}, "
                     f"NL {r['counts']['num_links']}")
        for stage, ms in r["staged"].items():
            lines.append(f"  staged {stage:<22} {ms:9.3f}")
        for stage, ms in r["fast"].items():
            lines.append(f"  fast   {stage:<22} {ms:9.3f}")
        lines.append(f"  fused link_refinement (graph)   {r['fused_refinement_ms']:9.3f}")
        lines.append(f"  same launches from Python       "
                     f"{r['refinement_launched_from_python_ms']:9.3f}")
        for stage, ms in r["light"].items():
            lines.append(f"  light  {stage:<22} {ms:9.3f}")
        if "reference_link_creation_ms" in r:
            lines.append(f"  reference link creation         "
                         f"{r['reference_link_creation_ms']:9.1f}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--device", default=None, help="cpu or cuda:N (default: first GPU)")
    parser.add_argument("--bins", type=int, default=256)
    parser.add_argument("--amin", default="1/1024")
    parser.add_argument("--methods", default="ar,iv")
    parser.add_argument("--repeats", type=int, default=10)
    parser.add_argument("--bounces", type=int, default=3)
    parser.add_argument("--reference", action="store_true")
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args(argv)
    devices = WarpBackend.devices()
    device = args.device or next((d.name for d in devices if d.kind == "gpu"), "cpu")
    backend = WarpBackend(device)
    load_s = backend.warmup()
    results = [bench_method(backend, LinkConfig(args.bins, parse_amin(args.amin), method),
                            args.repeats, args.bounces, args.reference)
               for method in args.methods.split(",")]
    info = next(d for d in devices if d.name == device)
    document = {"device": device, "description": info.description, "module_load_s": load_s,
                "numpy": np.__version__, "results": results}
    if args.out is not None:
        args.out.write_text(json.dumps(document, indent=2, default=str))
    print(_table(device, load_s, results))


if __name__ == "__main__":
    main()
