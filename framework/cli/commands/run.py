"""``linkbench run SCENARIO.yaml``: the sweep, with a progress bar, then Table 1's counts.

Ctrl-C stops the sweep after the point files already written (each is written whole or not at
all), rebuilds the tables from them and prints the ``--resume`` command that continues it.

Exit status: 0 when every point is ``ok`` or ``unchecked``, 1 when any ended in ``error`` or
``mismatch`` (the tables are written all the same, and one line names the failed points), 2 on
bad input (scenario, options, ``--out``), 130 when interrupted.
"""

from __future__ import annotations

import shlex
import sys
from pathlib import Path
from typing import Optional

import pandas as pd
import typer
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from framework.cli.console import make_console, summary_tables
from framework.core.atomic import check_output_directory
from framework.core.errors import ConfigError
from framework.core.stages import target_label
from framework.harness.results import RunDirectory
from framework.harness.runner import (
    Job,
    Sweep,
    new_run_id,
    plan,
    planned_points,
    start_or_resume,
    unavailable_backends,
)
from framework.harness.scenario import load_scenario

DEFAULT_SCENARIO = "default"  # a shipped scenario (framework/scenarios/default.yaml)
INTERRUPTED = 130  # the shell's status for a process ended by SIGINT
FAILED = 1  # some points ended in error or mismatch
FAILED_STATUSES = ("error", "mismatch")
SHOWN_FAILURES = 5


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


def _sweep(console, sweep: Sweep, todo: list[Job], name: str) -> None:
    columns = (TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
               TimeElapsedColumn())
    with Progress(*columns, console=console, transient=False) as progress:
        task = progress.add_task(name, total=len(todo))
        for job in todo:
            progress.update(task, description=f"{target_label(job.target.backend, job.target.device.name)} "
                                              f"{job.point.config.label()}")
            summary = sweep.run_job(job)
            if summary["status"] in ("error", "mismatch"):
                progress.console.print(f"[red]{job.ident}: {summary['status']}: "
                                       f"{summary['notes'].splitlines()[0]}[/red]")
            if summary.get("throttled"):
                progress.console.print(f"[yellow]{job.ident}: the GPU was throttled[/yellow]")
            sweep.run_dir.write_tables()
            progress.advance(task)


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
        ) -> None:
    """Run a scenario sweep and write a tidy results table (CSV and JSON).

    Exits 1 when a point ends in error or mismatch (the tables are still written)."""
    if (resume or add_points) and out is None:
        raise ConfigError("command line", "--resume" if resume else "--add-points", True,
                          "--out DIR, the run directory to continue")
    if add_points and not resume:
        raise ConfigError("command line", "--add-points", True, "--resume as well")
    console = make_console()
    loaded = load_scenario(scenario, memory_limit_gb)
    configs = len({point.config for point in loaded.points})
    console.print(f"{loaded.name}: {configs} configurations; finding backends and devices ...")
    new_id = new_run_id(loaded)
    out = check_output_directory(out or Path("results") / new_id, "--out")
    backends, devices = _split(backend), _split(device)
    jobs = plan(loaded, backends, devices)
    for name, reason in unavailable_backends().items():
        console.print(f"[yellow]skipped backend {name}: {reason}[/yellow]")
    run_dir, run_id, messages = start_or_resume(
        loaded, out, resume, shlex.join(["linkbench", *sys.argv[1:]]),
        planned_points(loaded, backends, devices), add_points, new_id)
    for message in messages:
        console.print(f"[yellow]{message}[/yellow]")
    done = run_dir.finished()
    todo = [job for job in jobs if job.ident not in done]
    if done:
        console.print(f"resuming {run_id}: {len(jobs) - len(todo)} of {len(jobs)} points done")
    try:
        _sweep(console, Sweep(loaded, run_dir, run_id), todo, loaded.name)
    except KeyboardInterrupt:
        _interrupted(console, run_dir, len(jobs))
    rows, summaries = run_dir.write_tables()
    for table in summary_tables(summaries, rows):
        console.print(table)
    console.print(f"results: {run_dir.path}/results.csv, summary.csv, results.json; the full "
                  f"Table 1: linkbench report {run_dir.path}")
    failures = failed_points(summaries)
    if failures:
        typer.secho(failures, fg=typer.colors.RED, err=True)
        raise typer.Exit(code=FAILED)


def register(app: typer.Typer) -> None:
    app.command()(run)
