"""A report directory: Markdown and CSV tables, PNG plots and an HTML page that shows them all."""

from __future__ import annotations

from pathlib import Path
from typing import Callable

from framework.core.errors import ConfigError
from framework.harness.results import write_atomic
from framework.report import interactive, plots
from framework.report.floor import floor_table
from framework.report.load import Measurements
from framework.report.render import csv_text, html_fragment, markdown_body, page, render
from framework.report.table2 import table2
from framework.report.tables import Table, derived_table, stats_table, table1

TABLES: dict[str, Callable[[Measurements], Table]] = {
    "1": table1, "2": table2, "derived": derived_table, "floor": floor_table,
    "stats": stats_table}
PLOTS = {"links_per_second.png": plots.links_per_second, "stages.png": plots.stage_breakdown}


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


def write_site(m: Measurements, directory: Path) -> list[Path]:
    """Writes table1.md (Table 1 with the derived figures and the links-per-second plot),
    table2.md (Table 2, the bandwidth floor and the stage breakdown), a CSV of each table,
    stats.csv, the PNG plots and index.html (the interactive charts, with plotly, then the
    tables and the PNG plots). Files are rewritten atomically.

    Returns:
        The paths written.
    """
    directory = Path(directory)
    tables = {name: build(m) for name, build in TABLES.items()}
    images = {name: draw(m, directory / name) for name, draw in PLOTS.items()}
    documents = {
        "table1.md": _with_plots(render(tables["1"], m, "md") + markdown_body(tables["derived"]),
                                 ["links_per_second.png"]),
        "table2.md": _with_plots(render(tables["2"], m, "md") + _section(tables["floor"]),
                                 ["stages.png"]),
        **{f"{'table' + n if n in ('1', '2') else n}.csv": csv_text(t) for n, t in tables.items()},
    }
    body = "\n".join(html_fragment(tables[n], m, 2, header=n == "1")
                     for n in ("1", "2", "floor", "derived"))
    charts = interactive.charts_html(m) if interactive.available() else ""
    body = charts + "\n" + body  # the interactive charts open the page, the tables below
    body += "".join(f"<h2>{name[:-4].replace('_', ' ')}</h2><img src='{name}' alt='{name}'>"
                    for name in PLOTS)
    documents["index.html"] = page(f"linkbench report: {m.meta['run_id']}", body)
    for name, text in documents.items():
        write_atomic(directory / name, text)
    return sorted([*images.values(), *(directory / name for name in documents)])
