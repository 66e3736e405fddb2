"""The ``linkbench`` command line (also ``python -m framework``)."""

from __future__ import annotations

import importlib
import sys
from importlib.metadata import PackageNotFoundError
from importlib.metadata import version as distribution_version

import typer

from framework.cli.commands import COMMAND_MODULES
from framework.core.errors import LinkbenchError

app = typer.Typer(add_completion=False, no_args_is_help=True, pretty_exceptions_enable=False,
                  help="Data-parallel hierarchical link creation for radiosity: run, compare, "
                       "render and report.")

def _version(value: bool) -> None:
    if value:
        typer.echo(f"linkbench {package_version()}")
        raise typer.Exit()


@app.callback()
def _options(version: bool = typer.Option(False, "--version", callback=_version, is_eager=True,
                                          help="Print linkbench's version and exit.")) -> None:
    """Data-parallel hierarchical link creation for radiosity: run, compare, render and report."""


for _module in COMMAND_MODULES:
    importlib.import_module(f"framework.cli.commands.{_module}").register(app)


def package_version() -> str:
    """The installed distribution's version ("unknown" when run from an uninstalled tree)."""
    try:
        return distribution_version("linkbench")
    except PackageNotFoundError:
        return "unknown"


def main() -> None:
    """Entry point: runs the app, turning linkbench's own errors into one clear line."""
    try:
        app()
    except LinkbenchError as error:
        typer.secho(f"error: {error}", fg=typer.colors.RED, err=True)
        sys.exit(2)
