"""``linkbench backends``: what is installed, on which devices, and why something is not."""

from __future__ import annotations

import typer
from rich.table import Table

from framework.cli.console import make_console
from framework.harness.measure.environment import backend_inventory


def backends() -> None:
    """List registered backends, their devices, and the reason any is unavailable (a device is
    ``ok`` only after a tiny kernel compiled and ran on it; otherwise ``unusable``, with why)."""
    table = Table(title="linkbench backends")
    for column in ("backend", "status", "device", "kind", "description"):
        table.add_column(column)
    for name, info in backend_inventory().items():
        if not info["available"]:
            table.add_row(name, "[red]unavailable[/red]", "", "", info["error"])
            continue
        if not info["devices"]:
            table.add_row(name, "[yellow]no device[/yellow]", "", "", "")
        for device in info["devices"]:
            if device.get("unusable"):
                table.add_row(name, "[red]unusable[/red]", device["name"], device["kind"],
                              device["unusable"])
                continue
            table.add_row(name, "[green]ok[/green]", device["name"], device["kind"],
                          device["description"])
        for reason in info.get("absent", []):
            table.add_row(name, "[yellow]absent[/yellow]", "", "gpu", reason)
    make_console().print(table)


def register(app: typer.Typer) -> None:
    app.command()(backends)
