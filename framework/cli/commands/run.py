"""``linkbench run SCENARIO.yaml``: the sweep, with a progress bar, then Table 1's counts."""

from __future__ import annotations

import shlex
import sys
from pathlib import Path
from typing import Optional

import typer
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from framework.cli.console import counts_table, make_console
from framework.harness.runner import Sweep, new_run_id, plan, start_or_resume, unavailable_backends
from framework.harness.scenario import load_scenario

DEFAULT_SCENARIO = Path("scenarios/default.yaml")


def _split(values: Optional[list[str]]) -> list[str] | None:
    if not values:
        return None
    return [v for value in values for v in value.split(",") if v]


def run(scenario: Path = typer.Argument(DEFAULT_SCENARIO, help="Scenario YAML file."),
        backend: Optional[list[str]] = typer.Option(None, "--backend", "-b",
                                                    help="Backend name(s), overrides the scenario."),
        device: Optional[list[str]] = typer.Option(None, "--device", "-d",
                                                   help="Device name(s) or kind (cpu, gpu)."),
        out: Optional[Path] = typer.Option(None, "--out", "-o", help="Run directory (new)."),
        resume: bool = typer.Option(False, help="Continue the run in --out, skipping finished points."),
        memory_limit_gb: Optional[float] = typer.Option(None, help="Refuse points estimated above this."),
        ) -> None:
    """Run a scenario sweep and write a tidy results table (CSV and JSON)."""
    console = make_console()
    loaded = load_scenario(scenario, memory_limit_gb)
    jobs = plan(loaded, _split(backend), _split(device))
    for name, reason in unavailable_backends().items():
        console.print(f"[yellow]skipped backend {name}: {reason}[/yellow]")
    out = out or Path("results") / new_run_id(loaded)
    run_dir, run_id = start_or_resume(loaded, out, resume, shlex.join(["linkbench", *sys.argv[1:]]))
    done = run_dir.finished()
    todo = [job for job in jobs if job.ident not in done]
    if done:
        console.print(f"resuming {run_id}: {len(jobs) - len(todo)} of {len(jobs)} points done")
    sweep = Sweep(loaded, run_dir, run_id)
    columns = (TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn())
    with Progress(*columns, console=console, transient=False) as progress:
        task = progress.add_task(loaded.name, total=len(todo))
        for job in todo:
            progress.update(task, description=f"{job.target.backend}:{job.target.device.name} "
                                              f"{job.point.config.label()}")
            summary = sweep.run_job(job)
            if summary["status"] in ("error", "mismatch"):
                progress.console.print(f"[red]{job.ident}: {summary['status']}: "
                                       f"{summary['notes'].splitlines()[0]}[/red]")
            run_dir.write_tables()
            progress.advance(task)
    rows, summaries = run_dir.write_tables()
    console.print(counts_table(summaries, rows))
    console.print(f"results: {run_dir.path}/results.csv, summary.csv, results.json")


def register(app: typer.Typer) -> None:
    app.command()(run)
