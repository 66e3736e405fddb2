"""``linkbench run SCENARIO.yaml``: the sweep, with a progress bar, then Table 1's counts.

Ctrl-C stops the sweep after the point files already written (each is written whole or not at
all), rebuilds the tables from them and prints the ``--resume`` command that continues it.

With ``--cluster ray`` each point is a task on a Ray cluster's worker that holds its device
alone (``framework.harness.cluster.driver``, ``docs/cluster.md``); the driver writes the same run
directory as a local run.

Exit status: 0 when every point is ``ok`` or ``unchecked``, 1 when any ended in ``error`` or
``mismatch`` (the tables are written all the same, and one line names the failed points) or a
cluster lost a point after its retries (one line names it, with the ``--resume`` command), 2 on
bad input (scenario, options, ``--out``), 130 when interrupted.
"""

from __future__ import annotations

import shlex
import sys
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Callable, Iterator, Optional

import pandas as pd
import typer
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from framework.cli.console import make_console, summary_tables
from framework.core.atomic import check_output_directory
from framework.core.errors import ConfigError
from framework.core.stages import target_label
from framework.harness.cluster import driver as ray_cluster
from framework.harness.results.directory import RunDirectory
from framework.harness.sweep.runner import (
    Job,
    Sweep,
    check_point_names,
    left_out,
    new_run_id,
    sweep_jobs,
    planned_points,
    selected_backends,
    start_or_resume,
    unavailable_backends,
)
from framework.harness.sweep.scenario import Scenario, load_scenario
from framework.report.load import host_labelled

DEFAULT_SCENARIO = "default"  # a shipped scenario (framework/scenarios/default.yaml)
INTERRUPTED = 130  # the shell's status for a process ended by SIGINT
FAILED = 1  # some points ended in error or mismatch
FAILED_STATUSES = ("error", "mismatch")
SHOWN_FAILURES = 5
CLUSTERS = ("ray",)


def _split(values: Optional[list[str]]) -> list[str] | None:
    if not values:
        return None
    return [v for value in values for v in value.split(",") if v]


def resume_command(argv: list[str], out: Path) -> str:
    """The command line that continues an interrupted run: ``argv`` with ``--resume`` and
    ``--out`` (where it lacked them)."""
    args = list(argv)
    if not any(a in ("--out", "-o") or a.startswith("--out=") for a in args):
        args += ["--out", str(out)]
    if "--resume" not in args:
        args.append("--resume")
    return shlex.join(["linkbench", *args])


class _Bar:
    """The sweep's progress bar: ``started`` names the point being measured, ``finished``
    says what failed, rebuilds the tables and advances (as points finish, here or on a
    cluster)."""

    def __init__(self, progress: Progress, sweep: Sweep, total: int, name: str):
        self.progress, self.sweep = progress, sweep
        self.task = progress.add_task(name, total=total)

    def started(self, job: Job) -> None:
        where = f" on {job.host}" if job.host else ""
        label = target_label(job.target.backend, job.target.device.name)
        self.progress.update(self.task, description=f"{label}{where} {job.point.config.label()}")

    def finished(self, job: Job, summary: dict[str, Any]) -> None:
        if summary["status"] in ("error", "mismatch"):
            self.progress.console.print(f"[red]{job.ident}: {summary['status']}: "
                                        f"{summary['notes'].splitlines()[0]}[/red]")
        if summary.get("throttled"):
            self.progress.console.print(f"[yellow]{job.ident}: the GPU was throttled[/yellow]")
        self.sweep.run_dir.write_tables()
        self.progress.advance(self.task)


@contextmanager
def _progress(console, sweep: Sweep, todo: list[Job], name: str) -> Iterator[_Bar]:
    columns = (TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
               TimeElapsedColumn())
    with Progress(*columns, console=console, transient=False) as progress:
        yield _Bar(progress, sweep, len(todo), name)


def _sweep(console, sweep: Sweep, todo: list[Job], name: str) -> None:
    """The local sweep: one job after the other, on this machine."""
    with _progress(console, sweep, todo, name) as bar:
        for job in todo:
            bar.started(job)
            bar.finished(job, sweep.run_job(job))


def _arrived(bar: _Bar) -> Callable[[Job, dict[str, Any]], None]:
    """What a cluster's driver calls as each point arrives: the bar names it and advances."""
    def arrived(job: Job, summary: dict[str, Any]) -> None:
        bar.started(job)
        bar.finished(job, summary)
    return arrived


def _interrupted(console, run_dir: RunDirectory, total: int) -> None:
    run_dir.write_tables()
    done = len(run_dir.finished())
    console.print(f"interrupted: {done} of {total} points written to {run_dir.path}; continue "
                  f"with:\n  {resume_command(sys.argv[1:], run_dir.path)}")
    raise typer.Exit(code=INTERRUPTED)


def failed_points(summaries: pd.DataFrame) -> str | None:
    """One line on the points that ended in ``error`` or ``mismatch`` (None when none did):
    how many of how many, and the first SHOWN_FAILURES by backend, device and point."""
    failed = summaries[summaries["status"].isin(FAILED_STATUSES)]
    if failed.empty:
        return None
    names = [f"{target_label(r.backend, r.device)} {r.point} ({r.status})"
             for r in failed.itertuples()][:SHOWN_FAILURES]
    more = f" and {len(failed) - SHOWN_FAILURES} more" if len(failed) > SHOWN_FAILURES else ""
    return f"{len(failed)} of {len(summaries)} points failed: {', '.join(names)}{more}"


def _check_options(out: Path | None, resume: bool, add_points: bool, cluster: str | None,
                   address: str | None, retries: int | None, pool: bool = False) -> None:
    """Raises ConfigError for options that do not go together (naming the option)."""
    if (resume or add_points) and out is None:
        raise ConfigError("command line", "--resume" if resume else "--add-points", True,
                          "--out DIR, the run directory to continue")
    if add_points and not resume:
        raise ConfigError("command line", "--add-points", True, "--resume as well")
    if cluster is not None and cluster not in CLUSTERS:
        raise ConfigError("command line", "--cluster", cluster, f"one of {list(CLUSTERS)}")
    for option, value in (("--address", address), ("--retries", retries),
                          ("--pool", pool or None)):
        if value is not None and cluster is None:
            raise ConfigError("command line", option, value, "--cluster as well")
    if retries is not None and retries < 0:
        raise ConfigError("command line", "--retries", retries, "an integer >= 0")


def _start(console, loaded: Scenario, out: Path, resume: bool, add_points: bool,
           points: list, jobs: list[Job], new_id: str,
           hosts: dict[str, Any] | None = None) -> tuple[Sweep, list[Job]]:
    """Creates or reopens the run directory; returns its Sweep and the jobs still to run."""
    run_dir, run_id, messages = start_or_resume(
        loaded, out, resume, shlex.join(["linkbench", *sys.argv[1:]]), points, add_points,
        new_id, hosts)
    for message in messages:
        console.print(f"[yellow]{message}[/yellow]")
    done = run_dir.finished()
    todo = [job for job in jobs if job.ident not in done]
    if done:
        console.print(f"resuming {run_id}: {len(jobs) - len(todo)} of {len(jobs)} points done")
    return Sweep(loaded, run_dir, run_id), todo


def _run_locally(console, loaded: Scenario, out: Path, resume: bool, add_points: bool,
                 backends: list[str] | None, devices: list[str] | None,
                 new_id: str) -> tuple[RunDirectory, list[str]]:
    jobs = sweep_jobs(loaded, backends, devices)
    selected = selected_backends(planned_points(loaded, backends, devices))
    for name, reason in unavailable_backends(selected).items():
        console.print(f"[yellow]skipped backend {name}: {reason}[/yellow]")
    for label, cause in left_out(planned_points(loaded, backends, devices)).items():
        console.print(f"[yellow]left out {label}: {cause}[/yellow]")
    sweep, todo = _start(console, loaded, out, resume, add_points,
                         planned_points(loaded, backends, devices), jobs, new_id)
    try:
        _sweep(console, sweep, todo, loaded.name)
    except KeyboardInterrupt:
        _interrupted(console, sweep.run_dir, len(jobs))
    return sweep.run_dir, []


def _run_on_ray(console, loaded: Scenario, out: Path, resume: bool, add_points: bool,
                backends: list[str] | None, devices: list[str] | None, new_id: str,
                address: str | None, retries: int,
                pool: bool = False) -> tuple[RunDirectory, list[str]]:
    """The sweep as tasks on a Ray cluster; returns the run directory and the lost points."""
    points = planned_points(loaded, backends, devices)
    check_point_names(loaded, points)  # before any worker is asked
    with ray_cluster.connected(address) as ray:
        cluster = ray_cluster.survey_cluster(ray, loaded, backends, devices, pool)
        for line in cluster.messages:
            console.print(line)
        for name, reason in cluster.hosts["unavailable"].items():
            console.print(f"[yellow]skipped backend {name}: {reason}[/yellow]")
        sweep, todo = _start(console, loaded, out, resume, add_points, points, cluster.jobs,
                             new_id, cluster.hosts)
        try:
            with _progress(console, sweep, todo, loaded.name) as bar:
                lost = ray_cluster.dispatch(ray, cluster, sweep, todo, retries, _arrived(bar))
        except KeyboardInterrupt:
            _interrupted(console, sweep.run_dir, len(cluster.jobs))
    return sweep.run_dir, lost


def run(scenario: str = typer.Argument(DEFAULT_SCENARIO, help="A shipped scenario's name (linkbench "
                                      "scenarios lists them) or a scenario YAML file."),
        backend: Optional[list[str]] = typer.Option(None, "--backend", "-b",
                                                    help="Backend name(s), overrides the scenario."),
        device: Optional[list[str]] = typer.Option(None, "--device", "-d",
                                                   help="Device name(s) or kind (cpu, gpu)."),
        out: Optional[Path] = typer.Option(None, "--out", "-o", help="Run directory (new)."),
        resume: bool = typer.Option(False, "--resume", metavar="",
                                    help="Continue the run in --out, skipping finished "
                                                "points; the scenario must be unchanged."),
        add_points: bool = typer.Option(False, "--add-points", metavar="",
                                        help="With --resume: accept a scenario that adds points "
                                             "(each point file records its measure settings)."),
        memory_limit_gb: Optional[float] = typer.Option(None, help="Refuse points estimated above this."),
        cluster: Optional[str] = typer.Option(None, "--cluster",
                                              help="Run each point as a task on a cluster: ray "
                                                   "(docs/cluster.md)."),
        address: Optional[str] = typer.Option(None, "--address",
                                              help="With --cluster ray: the cluster's address "
                                                   "(default RAY_ADDRESS); local starts one here."),
        retries: Optional[int] = typer.Option(None, "--retries",
                                              help="With --cluster: runs of a point again after "
                                                   f"its worker or node is lost (default "
                                                   f"{ray_cluster.RETRIES})."),
        pool: bool = typer.Option(False, "--pool", metavar="",
                                  help="With --cluster: hosts with the same devices share the "
                                       "points (each runs once, where a node is free) instead "
                                       "of each host running every point."),
        ) -> None:
    """Run a scenario sweep and write a tidy results table (CSV and JSON).

    Exits 1 when a point ends in error or mismatch (the tables are still written)."""
    _check_options(out, resume, add_points, cluster, address, retries, pool)
    console = make_console()
    loaded = load_scenario(scenario, memory_limit_gb)
    configs = len({point.config for point in loaded.points})
    console.print(f"{loaded.name}: {configs} configurations; finding backends and devices ...")
    new_id = new_run_id(loaded)
    out = check_output_directory(out or Path("results") / new_id, "--out")
    backends, devices = _split(backend), _split(device)
    try:
        if cluster is None:
            run_dir, lost = _run_locally(console, loaded, out, resume, add_points, backends,
                                         devices, new_id)
        else:
            run_dir, lost = _run_on_ray(console, loaded, out, resume, add_points, backends,
                                        devices, new_id, address,
                                        ray_cluster.RETRIES if retries is None else retries, pool)
        _finish(console, run_dir, lost, retries)
    finally:
        RunDirectory(out).release()  # the run directory's lock, taken when it was opened


def _finish(console, run_dir: RunDirectory, lost: list[str], retries: int | None) -> None:
    """The end of a run: the summary tables, then one line on what failed or was lost.

    Raises:
        typer.Exit: code FAILED where a point failed or was lost.
    """
    rows, summaries = run_dir.write_tables()
    summaries, rows = host_labelled(summaries, rows)
    for table in summary_tables(summaries, rows):
        console.print(table)
    console.print(f"results: {run_dir.path}/results.csv, summary.csv, results.json; the full "
                  f"Table 1: linkbench report {run_dir.path}")
    failures = failed_points(summaries)
    if failures:
        typer.secho(failures, fg=typer.colors.RED, err=True)
    if lost:
        typer.secho(lost_points(lost, ray_cluster.RETRIES if retries is None else retries,
                                resume_command(sys.argv[1:], run_dir.path)),
                    fg=typer.colors.RED, err=True)
    if failures or lost:
        raise typer.Exit(code=FAILED)


def lost_points(lost: list[str], retries: int, resume: str) -> str:
    """One line on the points a cluster lost after ``retries`` retries: how many, the first
    SHOWN_FAILURES, and the command that continues the run."""
    more = f" and {len(lost) - SHOWN_FAILURES} more" if len(lost) > SHOWN_FAILURES else ""
    return (f"{len(lost)} points lost after {retries} retries, left for --resume: "
            f"{', '.join(lost[:SHOWN_FAILURES])}{more}; continue with: {resume}")


def register(app: typer.Typer) -> None:
    app.command()(run)
