"""``linkbench scenarios``: the scenarios that ship with linkbench, each with its description and
an estimate of its time on this machine.

The estimate is a cost model, not a measurement: a run of one configuration costs a fixed part,
a part proportional to the link estimate (perfect-tree nodes x front bins, the memory
estimate's count) and the root round, one evaluation of the root oracle's CULL tests for each
of the F (F - 1) ordered face pairs and the refinement of those that survive (streamed in
chunks, ``framework.flow.roots``; counted as if every pair were refined, an upper bound), at
rates per backend fitted on a
2-core CPU; every job adds its start-up, and every configuration one reference run for the
correctness gate (none once cached).
"""

from __future__ import annotations

import typer
from rich.table import Table

from framework.cli.console import make_console
from framework.core.errors import LinkbenchError
from framework.core.yamlfile import load_yaml
from framework.flow.roots import num_root_pairs
from framework.harness.models.memory import tree_nodes
from framework.harness.sweep.runner import sweep_jobs
from framework.harness.sweep.scenario import Scenario, load_scenario, shipped_scenarios

START_S = 3.0  # imports, backend discovery, the first kernels' load
JOB_S = 0.25  # per point x backend x device: set-up, the point file, the tables rewritten
# Seconds per run: (fixed, per estimated link), on a CPU device; a GPU device is GPU_SPEEDUP
# times quicker in the per-link part.
RUN_COST = {"reference": (0.03, 2.4e-6)}
ACCELERATED_RUN_COST = (0.01, 3e-7)
# Seconds per root pair (its root link made, its oracle, scan and refine), on a CPU device:
# a chunk of 2^20 pairs of 1,500 random faces took 2.7 us a pair on the reference, 0.13-0.30
# on OpenCL (PoCL), Warp and Torch, 2 cores. Fitted before the root round culled pairs at the
# face level (only the survivors are now queued and refined; every pair is still tested), so
# an upper bound.
ROOT_PAIR_COST = {"reference": 2.7e-6}
ACCELERATED_ROOT_PAIR_COST = 2.5e-7
GPU_SPEEDUP = 20.0
BOUNCE_SHARE = 0.1  # each light bounce, as a share of link creation's time


def _run_s(backend: str, gpu: bool, links: int, pairs: int, bounces: int) -> float:
    """One run's seconds for ``links`` estimated links and ``pairs`` root pairs."""
    fixed, per_link = RUN_COST.get(backend, ACCELERATED_RUN_COST)
    per_pair = ROOT_PAIR_COST.get(backend, ACCELERATED_ROOT_PAIR_COST)
    speed = GPU_SPEEDUP if gpu else 1.0
    return ((fixed + per_link / speed * links) * (1.0 + BOUNCE_SHARE * bounces)
            + per_pair / speed * pairs)


def estimate_seconds(scenario: Scenario) -> float:
    """The cost model's seconds for ``linkbench run`` of ``scenario`` on this machine's
    backends and devices, with an empty reference cache.

    Raises:
        LinkbenchError: a backend the scenario names is not available here.
    """
    measure = scenario.measure
    runs = (measure.warmup + measure.repeats) * len(measure.modes)
    # per scene and configuration: the tree's links, and the root round's F (F - 1) pairs
    keys = {(p.scene, p.config): scenario.scene_of(p) for p in scenario.points}
    links = {key: tree_nodes(scene, key[1].a_min) * key[1].front_bins
             for key, scene in keys.items()}
    pairs = {key: num_root_pairs(len(scene.faces)) for key, scene in keys.items()}
    total = START_S + sum(_run_s("reference", False, links[key], pairs[key], measure.bounces)
                          for key in keys)
    for job in sweep_jobs(scenario):
        gpu = job.target.device.kind == "gpu"
        key = (job.point.scene, job.point.config)
        total += JOB_S + runs * _run_s(job.target.backend, gpu, links[key], pairs[key],
                                       measure.bounces)
    return total


def _duration(seconds: float) -> str:
    if seconds < 90:
        return f"~{max(1, round(seconds))} s"
    if seconds < 5400:
        return f"~{round(seconds / 60)} min"
    return f"~{seconds / 3600:.1f} h"


def scenarios() -> None:
    """List the shipped scenarios (run one by name: linkbench run smoke) with what each does
    and an estimate of its time here; animated ones are for linkbench animate."""
    table = Table(title="shipped scenarios", title_justify="left")
    for column in ("name", "points", "time here", "description"):
        table.add_column(column, overflow="fold")
    for name, path in shipped_scenarios().items():
        try:
            loaded = load_scenario(path)
        except LinkbenchError as error:
            if "animation" in (load_yaml(path) or {}):  # its own format: linkbench animate
                table.add_row(name, "-", "-", "animated: linkbench animate " + name)
            else:  # a scenario that cannot load here (a missing dependency) says why
                table.add_row(name, "-", "-", f"[red]cannot load here: {error}[/red]")
            continue
        description = " ".join(loaded.description.split())
        try:
            points, duration = str(len(sweep_jobs(loaded))), _duration(estimate_seconds(loaded))
        except LinkbenchError as error:  # it names backends or devices absent here
            points, duration = "-", "-"
            description = f"{description} [red](cannot run here: {error})[/red]"
        table.add_row(name, points, duration, description)
    make_console().print(table)


def register(app: typer.Typer) -> None:
    app.command()(scenarios)
