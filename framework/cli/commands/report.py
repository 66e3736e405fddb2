"""``linkbench report SOURCE``: the paper's tables (and plots) from a run or a benchmark JSON.

    linkbench report results/table1-... --table 1 --format md --out table1.md
    linkbench report results/table1-... --site reports/cpu      # tables, plots, index.html
    linkbench report benchmarks.json --table 2                  # pytest-benchmark JSON
"""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from framework.core.atomic import check_outputs
from framework.core.errors import ConfigError
from framework.harness.results import write_atomic
from framework.report import FORMATS, TABLES, build_table, load, render, write_site


def report(source: Path = typer.Argument(..., help="Run directory (linkbench run --out) or "
                                         "pytest-benchmark JSON (--benchmark-json)."),
           table: str = typer.Option("1", "--table", "-t",
                                     help=f"Which table: {', '.join(TABLES)} (1 and 2 as in the "
                                          "paper; derived figures; per-stage statistics)."),
           fmt: str = typer.Option("md", "--format", "-f", help=f"One of {', '.join(FORMATS)}."),
           out: Optional[Path] = typer.Option(None, "--out", "-o",
                                              help="Write the table to this file (else stdout)."),
           site: Optional[Path] = typer.Option(None, "--site",
                                               help="Write every table (md, csv), the PNG plots "
                                                    "and index.html into this directory."),
           ) -> None:
    """Report a run: the paper's Table 1 or 2 beside the GTX 260 figures, with ratios.

    An interrupted run reports what finished and lists what is missing; a malformed one is a
    clear error naming the file. Report files are derived and are rewritten.
    """
    if fmt not in FORMATS:
        raise ConfigError("command line", "--format", fmt, f"one of {list(FORMATS)}")
    # Report files are derived, so an existing one is replaced (a regular file only).
    check_outputs({"--out": out}, force=True, directories={"--site": site})
    measurements = load(source)
    if site is not None:
        for path in write_site(measurements, site):
            typer.echo(f"wrote {path}")
        return
    text = render(build_table(measurements, table), measurements, fmt)
    if out is None:
        typer.echo(text, nl=False)
        return
    write_atomic(out, text)
    typer.echo(f"wrote {out}")


def register(app: typer.Typer) -> None:
    """Adds ``report`` to the ``linkbench`` app."""
    app.command()(report)
