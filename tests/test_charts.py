"""Charts a reader can trust: one colour per backend in matplotlib and plotly, log axes of
whole decades, errored points drawn as such, no table wider than the page."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from framework.report import interactive, plots
from framework.report.archive import opened
from framework.report.colours import BACKEND_COLOURS, backend_colour, decades
from framework.report.figures import archives_under
from framework.report.load import load_run
from framework.report.formats import MAX_COLUMNS, column_parts

REPORTS = Path(__file__).resolve().parents[1] / "reports"


@pytest.fixture(scope="module")
def measured():
    """The runs of the newest committed archive, read."""
    archives = archives_under(REPORTS)
    if not archives:
        pytest.skip("no committed archive under reports/")
    with opened(archives[-1]) as archive:
        runs = [archive.path(p) for p in archive.parts("run")]
        yield [load_run(run) for run in runs]


def _errored(m):
    """``m`` with its first point marked errored and its times removed."""
    point = m.summaries.iloc[0]["point"]
    m.summaries.loc[m.summaries["point"] == point, "status"] = "error"
    m.rows = m.rows[m.rows["point"] != point]
    return m


def test_colour_per_backend_is_fixed_and_plugins_are_stable():
    assert backend_colour("warp") == BACKEND_COLOURS["warp"]
    assert backend_colour("myplugin") == backend_colour("myplugin")
    assert len(set(BACKEND_COLOURS.values())) == len(BACKEND_COLOURS)


@pytest.mark.parametrize("values, span", [([0.5, 20.0], (-1, 2)), ([3.0, 3.0], (0, 1)),
                                          ([0.0, float("nan")], None), ([1.0, 100.0], (0, 2))])
def test_decades_cover_every_positive_value(values, span):
    assert decades(values) == span


def test_plotly_and_matplotlib_share_the_backend_colours(measured):
    pytest.importorskip("plotly", reason="plotly is not installed (pip install 'linkbench[report]')")
    m = measured[0]
    backend = m.summaries["backend"].iloc[0]
    figure = interactive._links_figure(m)
    bars = [t for t in figure.data if t.type == "bar" and t.name.startswith(backend)]
    assert bars and all(t.marker.color == backend_colour(backend) for t in bars)
    assert figure.layout.yaxis.dtick == 1 and figure.layout.yaxis.type == "log"
    plt = plots.pyplot()
    fig, ax = plt.subplots()
    plots._method_panel(ax, m, plots._per_method(m), "ar")
    colours = {line.get_label(): line.get_color() for line in ax.get_lines()}
    assert backend_colour(backend) in colours.values()
    low, high = ax.get_ylim()
    assert np.log10(low) == int(np.log10(low)) and np.log10(high) == int(np.log10(high))
    plt.close(fig)


def test_errored_point_is_marked_not_absent(measured):
    pytest.importorskip("plotly", reason="plotly is not installed (pip install 'linkbench[report]')")
    m = _errored(measured[0])
    figure = interactive._links_figure(m)
    crosses = [t for t in figure.data if t.name.endswith(": errored")]
    assert crosses and crosses[0].marker.symbol == "x"
    plt = plots.pyplot()
    fig, ax = plt.subplots()
    per = plots._per_method(m)
    method = m.summaries.iloc[0]["point"].split("-")[0]
    plots._method_panel(ax, m, per, method)
    assert any(line.get_marker() == "x" and len(line.get_xdata()) for line in ax.get_lines())
    plt.close(fig)


def test_wide_tables_are_split_and_keep_their_row_names():
    frame = pd.DataFrame({"bins": [64], "A_min": ["1/16"], "row": ["ours"],
                          **{f"AR c{i}": [i] for i in range(8)},
                          **{f"IV c{i}": [i] for i in range(8)}})
    parts = column_parts(frame)
    assert all(len(p.columns) <= MAX_COLUMNS for p in parts) and len(parts) == 2
    assert all(list(p.columns[:3]) == ["bins", "A_min", "row"] for p in parts)
    assert [c for p in parts for c in p.columns[3:]] == list(frame.columns[3:])


def test_committed_pages_have_no_table_wider_than_the_page():
    for archive in archives_under(REPORTS):
        page = Path(str(archive).removesuffix(".tar.gz"))
        for markdown in page.rglob("*.md"):
            for line in markdown.read_text(encoding="utf-8").splitlines():
                if line.startswith("|"):
                    cells = line.count("|") - 1 - line.count("\\|")
                    assert cells <= MAX_COLUMNS, f"{markdown}: {cells} columns: {line[:80]}"


def test_chart_json_does_not_depend_on_plotly_templates_or_encoding(measured, monkeypatch):
    """The pages regenerate byte for byte from an archive under any plotly release: the JSON
    is the project's (its own template, plain lists, NaN as null), not plotly's default."""
    pytest.importorskip("plotly", reason="plotly is not installed (pip install 'linkbench[report]')")
    import json

    import plotly.io as pio

    m = measured[0]
    written = interactive.figure_json(interactive._links_figure(m))
    monkeypatch.setattr(pio.templates, "default", "ggplot2")
    assert interactive.figure_json(interactive._links_figure(m)) == written
    figure = json.loads(written)
    assert figure["layout"]["template"] == interactive.TEMPLATE
    assert "bdata" not in written and all(isinstance(trace.get("y", []), list)
                                          for trace in figure["data"])
    nan = interactive._links_figure(m)
    nan.add_bar(name="gap", x=["a", "b"], y=np.array([1.0, np.nan]))
    assert json.loads(interactive.figure_json(nan))["data"][-1]["y"] == [1.0, None]
