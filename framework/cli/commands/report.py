"""``linkbench report SOURCE``: the paper's tables (and plots) from a run or a benchmark JSON.

    linkbench report results/table1-... --table 1 --format md --out table1.md
    linkbench report results/table1-... --site reports/cpu      # tables, plots, index.html
    linkbench report RUN --site OUT --frames ANIMATE_RESULTS     # with the frame rates
    linkbench report ANIMATE_RESULTS --frames MORE --format csv  # the frame-rate table alone
    linkbench report benchmarks.json --table 2                  # pytest-benchmark JSON
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Optional

import typer

from framework.core.atomic import check_not_inputs, check_outputs
from framework.harness.results.frames import FILES as FRAME_FILES
from framework.harness.results.frames import read_results
from framework.core.errors import ConfigError
from framework.harness.results.directory import write_atomic
from framework.report import FORMATS, TABLES, build_table, load, format_table, write_site
from framework.report.archive import is_archive
from framework.report.archive_site import report_archive
from framework.report.load import input_files
from framework.report.formats import page_tables
from framework.report.site import frames_table, site_files
from framework.report.interactive import FrameRun
from framework.report.plotly_js import write_shared
from framework.report.quality_times import quality_times, read_quality


def report(source: Path = typer.Argument(..., help="Run directory (linkbench run --out), "
                                         "pytest-benchmark JSON (--benchmark-json), a "
                                         "card's archive (.tar.gz or directory, with --site), "
                                         "or a linkbench animate --results directory (its "
                                         "frame-rate table, with those of --frames)."),
           table: str = typer.Option("1", "--table", "-t",
                                     help=f"Which table: {', '.join(TABLES)} (1 and 2 as in the "
                                          "paper; derived figures; per-stage statistics)."),
           fmt: str = typer.Option("md", "--format", "-f", help=f"One of {', '.join(FORMATS)}."),
           out: Optional[Path] = typer.Option(None, "--out", "-o",
                                              help="Write the table to this file (else stdout)."),
           site: Optional[Path] = typer.Option(None, "--site",
                                               help="Write every table (md, csv), the PNG plots "
                                                    "and index.html into this directory."),
           frames: Optional[list[Path]] = typer.Option(
               None, "--frames", help="With --site, or after an animate --results SOURCE: a "
                                      "linkbench animate --results directory, for the "
                                      "frame-rate chart and table (repeatable)."),
           plotly_js: Optional[Path] = typer.Option(
               None, "--plotly-js", help="With --site: write one shared compressed plotly.js "
                                         "to this file and load it from there, instead of "
                                         "inline in index.html (for several sites side by "
                                         "side)."),
           quality: Optional[Path] = typer.Option(
               None, "--quality", help="With --site: a quality.csv of linkbench quality, set "
                                       "against this run's times (error against ms per "
                                       "backend x device)."),
           ) -> None:
    """Report a run: the paper's Table 1 or 2 beside the GTX 260 figures, with ratios.

    An interrupted run reports what finished and lists what is missing; a malformed one is a
    clear error naming the file. Report files are derived and are rewritten.
    """
    if fmt not in FORMATS:
        raise ConfigError("command line", "--format", fmt, f"one of {list(FORMATS)}")
    if is_archive(source):  # a card's archive: its whole page, from the archive alone
        report_archive(source, site, plotly_js, typer.echo)
        return
    if is_frame_results(source):
        _report_frames([source, *(frames or [])], fmt, out, site)
        return
    # Report files are derived, so an existing one is replaced (a regular file only).
    check_outputs({"--out": out, "--plotly-js": plotly_js}, force=True,
                  directories={"--site": site})
    inputs = [*input_files(source), *(d / name for d in frames or [] for name in FRAME_FILES),
              *([quality] if quality else [])]
    site_outputs = {f"--site ({name})": site / name for name in site_files()} if site else {}
    check_not_inputs({"--out": out, "--plotly-js": plotly_js, **site_outputs}, inputs)
    check_outputs(site_outputs, force=True)  # a FIFO or directory among them, before the work
    measurements = load(source)
    if site is not None:
        _write_site(measurements, site, frames or [], plotly_js, quality)
        return
    for key, value in (("--frames", frames), ("--plotly-js", plotly_js), ("--quality", quality)):
        if value:
            shown = value[0] if isinstance(value, list) else value
            raise ConfigError("command line", key, str(shown), "--site DIR as well")
    text = format_table(build_table(measurements, table), measurements, fmt)
    if out is None:
        typer.echo(text, nl=False)
        return
    write_atomic(out, text)
    typer.echo(f"wrote {out}")


def is_frame_results(source: Path) -> bool:
    """Whether ``source`` is a ``linkbench animate --results`` directory (frames.json, and no
    run's manifest.json)."""
    return (source.is_dir() and (source / "frames.json").exists()
            and not (source / "manifest.json").exists())


def _report_frames(directories: list[Path], fmt: str, out: Path | None,
                   site: Path | None) -> None:
    """The frame-rate table of animate results ``directories`` (one row each, as a site's
    frames.csv), as markdown or CSV, to ``out`` or stdout."""
    if site is not None:
        raise ConfigError("command line", "--site", str(site),
                          "a run directory as SOURCE (animate results have no site of their own)")
    if fmt not in ("md", "csv"):
        raise ConfigError("command line", "--format", fmt, "md or csv for frame rates")
    check_outputs({"--out": out}, force=True)
    check_not_inputs({"--out": out}, [d / name for d in directories for name in FRAME_FILES])
    table = frames_table([FrameRun(*read_results(directory)) for directory in directories])
    text = page_tables(table) + "\n" if fmt == "md" else table.to_csv(index=False)
    if out is None:
        typer.echo(text, nl=False)
        return
    write_atomic(out, text)
    typer.echo(f"wrote {out}")


def _write_site(measurements, site: Path, frames: list[Path], plotly_js: Path | None,
                quality: Path | None) -> None:
    """The site, with the frame runs and quality.csv read first (a bad --frames directory or
    --quality file writes nothing)."""
    runs = [FrameRun(*read_results(directory)) for directory in frames]
    joined = None if quality is None else quality_times(measurements, read_quality(quality))
    shared = None
    if plotly_js is not None:
        typer.echo(f"wrote {write_shared(plotly_js)}")
        shared = Path(os.path.relpath(plotly_js.resolve(), site.resolve())).as_posix()
    for path in write_site(measurements, site, runs, shared, joined):
        typer.echo(f"wrote {path}")


def register(app: typer.Typer) -> None:
    """Adds ``report`` to the ``linkbench`` app."""
    app.command()(report)
