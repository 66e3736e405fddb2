"""A report directory: Markdown and CSV tables, PNG plots and an HTML page that shows them all."""

from __future__ import annotations

import html
from pathlib import Path
from typing import Callable

import pandas as pd

from framework.core.errors import ConfigError
from framework.harness.results.directory import write_atomic
from framework.report import interactive, plots
from framework.report.bandwidth_floor import floor_table
from framework.report.growth import growth_chart, growth_table
from framework.report.load import Measurements, by_card
from framework.report.quality_times import quality_markdown
from framework.report.formats import csv_text, html_fragment, markdown_body, page, format_table
from framework.report.table2 import table2
from framework.report.tables import Table, derived_table, stats_table, table1

TABLES: dict[str, Callable[[Measurements], Table]] = {
    "1": table1, "2": table2, "derived": derived_table, "floor": floor_table,
    "stats": stats_table, "growth": growth_table}
PLOTS = {"links_per_second.png": plots.links_per_second, "stages.png": plots.stage_breakdown}
GROWTH_FILES = ("growth.md", "growth.csv", "growth.png")  # only for a run over several scenes


def site_files() -> list[str]:
    """Every name ``write_site`` may write into its directory (to check against the inputs
    before any work)."""
    tables = [f"{'table' + n if n in ('1', '2') else n}.csv" for n in TABLES]
    return sorted({*PLOTS, *tables, *GROWTH_FILES, "table1.md", "table2.md", "frames.csv", "quality_times.md",
                   "quality_times.csv", "index.html"})


def build_table(m: Measurements, name: str) -> Table:
    """The table ``name`` (1, 2, derived, floor or stats) of ``m``.

    Raises:
        ConfigError: an unknown table name.
    """
    if name not in TABLES:
        raise ConfigError("command line", "--table", name, f"one of {list(TABLES)}")
    return TABLES[name](m)


def _with_plots(markdown: str, images: list[str]) -> str:
    return markdown + "".join(f"\n![{name[:-4].replace('_', ' ')}]({name})\n" for name in images)


def _section(table: Table) -> str:
    """A further table inside a page: its title as a heading, its notes, its blocks (nothing
    for a table without blocks)."""
    if not table.blocks:
        return ""
    notes = "".join(f"- {note}\n" for note in table.notes)
    return f"\n# {table.title}\n\n{notes}\n" + markdown_body(table)


def frames_table(runs: list[interactive.FrameRun]) -> pd.DataFrame:
    """One row per ``linkbench animate`` run: frames, NP and NL ranges, fps (median, worst) and
    the median ms of each phase."""
    rows = []
    for run in runs:
        s = run.summary
        rows.append({"run": run.label, "frames": s["frames"],
                     "NP": "-".join(map(str, s["NP"])), "NL": "-".join(map(str, s["NL"])),
                     "fps median": round(s["fps_median"], 2),
                     "fps worst": round(s["fps_worst"], 2),
                     **{f"{phase} ms": round(ms, 3) for phase, ms in s["median_ms"].items()}})
    return pd.DataFrame(rows)


def _html_tables(m: Measurements, tables: dict[str, Table]) -> str:
    """The tables of the HTML page; a run over several hosts has one section per card (the
    card and its hosts), each with its own Tables 1 and 2, floor and derived figures."""
    names = ("1", "2", "floor", "derived")
    parts = by_card(m)
    if len(parts) == 1 and not parts[0][0]:
        return "\n".join(html_fragment(tables[n], m, 2, header=n == "1") for n in names)
    sections = [html_fragment(Table("hosts", "Run over several hosts: one section per card",
                                    []), m, 2)]
    for title, part in parts:
        sections.append(f"<h2>{html.escape(title)}</h2>")
        sections += [html_fragment(TABLES[n](part), part, 3, header=False) for n in names]
    return "\n".join(sections)


def _frames_html(runs: list[interactive.FrameRun]) -> str:
    if not runs:
        return ""
    table = frames_table(runs).to_html(index=False, classes="linkbench", border=0)
    return ("<h2>Frame rates (linkbench animate)</h2><p>Medians over the frames after the "
            "warm-up; the worst frame gives fps worst; phases in ms.</p>" + table)


def _quality_html(table: pd.DataFrame) -> str:
    if table.empty:
        return ""
    shown = table.drop(columns=["a_min"]).assign(error=(100 * table["error"]).round(1),
                                                 bias=(100 * table["bias"]).round(1))
    return ("<h2>Quality against time</h2><p>Error and bias (%) against the path tracer, from "
            "quality.csv; LC and frame ms (links plus K bounces) from this run.</p>"
            + shown.to_html(index=False, classes="linkbench", border=0, float_format="{:.3g}".format))


def write_site(m: Measurements, directory: Path, frame_runs: list[interactive.FrameRun] = (),
               shared_plotly: str | None = None, quality: pd.DataFrame | None = None
               ) -> list[Path]:
    """Writes table1.md (Table 1 with the derived figures and the links-per-second plot),
    table2.md (Table 2, the bandwidth floor and the stage breakdown), growth.md (growth with
    the number of faces, for a run over several scenes, and its chart), a CSV of each table,
    stats.csv, the PNG plots and index.html (the interactive charts, with plotly, then the
    tables and the PNG plots). With ``frame_runs`` (``linkbench animate`` results) also
    frames.csv and a frame-rate chart and table; with ``quality`` (a ``quality_times`` table)
    quality_times.md, quality_times.csv and a chart of error against time. Files are
    rewritten atomically.

    Args:
        shared_plotly: the URL, relative to index.html, of a shared compressed plotly.js
            (``plotly_js.write_shared``); default: plotly.js inline.
    Returns:
        The paths written.
    """
    directory = Path(directory)
    tables = {name: build(m) for name, build in TABLES.items()}
    images = {name: draw(m, directory / name) for name, draw in PLOTS.items()}
    documents = {
        "table1.md": _with_plots(format_table(tables["1"], m, "md") + markdown_body(tables["derived"]),
                                 ["links_per_second.png"]),
        "table2.md": _with_plots(format_table(tables["2"], m, "md") + _section(tables["floor"]),
                                 ["stages.png"]),
        **{f"{'table' + n if n in ('1', '2') else n}.csv": csv_text(t) for n, t in tables.items()
           if n != "growth"},
    }
    body = _html_tables(m, tables)
    if tables["growth"].blocks:  # a run over several scenes
        images["growth.png"] = growth_chart(m, directory / "growth.png")
        documents["growth.md"] = _with_plots(format_table(tables["growth"], m, "md"),
                                             ["growth.png"])
        documents["growth.csv"] = csv_text(tables["growth"])
        body += (html_fragment(tables["growth"], m, 2, header=False)
                 + "<img src='growth.png' alt='growth.png'>")
    if frame_runs:
        documents["frames.csv"] = frames_table(list(frame_runs)).to_csv(index=False)
        body += _frames_html(list(frame_runs))
    if quality is not None and not quality.empty:
        documents["quality_times.md"] = quality_markdown(quality)
        documents["quality_times.csv"] = quality.to_csv(index=False)
        body += _quality_html(quality)
    charts = (interactive.charts_html(m, frame_runs, shared_plotly, quality)
              if interactive.available() else "")
    body = charts + "\n" + body  # the interactive charts open the page, the tables below
    body += "".join(f"<h2>{name[:-4].replace('_', ' ')}</h2><img src='{name}' alt='{name}'>"
                    for name in PLOTS)
    documents["index.html"] = page(f"linkbench report: {m.meta['run_id']}", body)
    for name, text in documents.items():
        write_atomic(directory / name, text)
    return sorted([*images.values(), *(directory / name for name in documents)])
