"""``linkbench check BACKEND``: the conformance gate of an installed backend, without a clone.

Runs ``framework.harness.gate.check`` (every device of the backend, the canonical box and random
scenes, AR and IV with push-down, staged and fused, link creation and light against the
reference), prints one row per case and exits 1 if any case fails: what a plugin's author runs
before publishing it.
"""

from __future__ import annotations

import typer
from rich.table import Table

from framework.cli.console import make_console
from framework.harness.gate.check import check_backend


def check(backend: str = typer.Argument(..., help="A registered backend's name."),
          device: list[str] = typer.Option(None, "--device", help="A device (name or kind); "
                                           "repeat for more. Default: every device present."),
          quick: bool = typer.Option(False, "--quick", help="Two configurations and two "
                                     "scenes instead of four and three.")) -> None:
    """Check BACKEND against the reference, stage by stage, on every device present."""
    console = make_console()
    table = Table(title=f"linkbench check {backend}")
    for column in ("device", "scene", "configuration", "mode", "result", "note"):
        table.add_column(column)
    failed = total = 0
    with console.status("checking against the reference..."):
        for row in check_backend(backend, device or None, quick):
            total += 1
            failed += not row.ok
            result = "[green]ok[/green]" if row.ok else "[red]FAILED[/red]"
            table.add_row(row.device, row.scene, row.config, row.mode, result, row.note)
    console.print(table)
    console.print(f"{total - failed} passed, {failed} failed")
    if failed:
        raise typer.Exit(1)


def register(app: typer.Typer) -> None:
    app.command()(check)
