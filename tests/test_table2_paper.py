"""Table 2 sets our per-stage times against the paper's only at the paper's configuration
(256 bins, A_min 1/1024, no push-down); elsewhere it says so and shows no ratio."""

from __future__ import annotations

import dataclasses
import textwrap

import pandas as pd
import pytest
from typer.testing import CliRunner

from framework.cli.app import app
from framework.report import load
from framework.report.paper import is_table2_config, table2_ms
from framework.report.table2 import table2
from tests.conftest import CORNELL_BOX

runner = CliRunner()
PAPER_COLUMNS = ["AR GTX 260", "AR ours / GTX 260", "IV GTX 260", "IV ours / GTX 260"]


@pytest.fixture(scope="module")
def measured(tmp_path_factory):
    """One small configuration (16 bins, A_min 1/4), AR and IV, on the reference."""
    root = tmp_path_factory.mktemp("table2")
    scenario = root / "tiny.yaml"
    scenario.write_text(textwrap.dedent(f"""\
        name: tiny
        scene: {CORNELL_BOX}
        axes: {{bins: [16], a_min: [1/4], method: [ar, iv], backend: [reference]}}
        measure: {{modes: [staged], warmup: 0, repeats: 2, bounces: 1}}
        """))
    result = runner.invoke(app, ["run", str(scenario), "--out", str(root / "run")])
    assert result.exit_code == 0, result.output
    return load(root / "run")


def _as_paper_config(m):
    """The same measurements relabelled as made at 256 bins, A_min 1/1024."""
    def relabel(frame: pd.DataFrame) -> pd.DataFrame:
        frame = frame.copy()
        for column, value in (("bins", 256), ("a_min", 1 / 1024), ("a_min_label", "1/1024")):
            if column in frame:
                frame[column] = value
        return frame
    return dataclasses.replace(m, rows=relabel(m.rows), summaries=relabel(m.summaries))


def test_elsewhere_table2_shows_no_paper_figures_and_says_why(measured):
    (block,) = table2(measured).blocks
    assert block.frame[PAPER_COLUMNS].isna().all().all(), block.frame[PAPER_COLUMNS]
    assert all("not the paper's configuration (256 bins, A_min 1/1024" in note
               for note in block.notes), block.notes
    assert block.frame["AR ms"].notna().any()


def test_at_the_paper_configuration_table2_divides_by_the_paper(measured):
    (block,) = table2(_as_paper_config(measured)).blocks
    oracle = block.frame.set_index("stage").loc["Link refinement: oracle"]
    assert oracle["AR GTX 260"] == table2_ms("oracle", "ar")
    assert oracle["AR ours / GTX 260"] == pytest.approx(oracle["AR ms"] / oracle["AR GTX 260"])
    assert not any("not the paper's" in note for note in block.notes)


def test_the_markdown_report_names_the_configuration(measured):
    result = runner.invoke(app, ["report", str(measured.source), "--table", "2"])
    assert result.exit_code == 0, result.output
    assert "not the paper's configuration" in result.output


@pytest.mark.parametrize("bins, a_min, push_down, expected", [
    (256, 1 / 1024, 0, True), (256, 1 / 16, 0, False), (64, 1 / 1024, 0, False),
    (256, 1 / 1024, 1, False)])
def test_the_paper_configuration_is_256_bins_at_1_1024(bins, a_min, push_down, expected):
    assert is_table2_config(bins, a_min, push_down) is expected


def test_the_stage_chart_names_a_configuration_that_is_not_the_papers(measured):
    from framework.report.plots import stage_bars
    labels = [label for label, _ in stage_bars(measured)]
    assert "reference:cpu AR (16 bins, 1/4)" in labels, labels
    assert "reference:cpu AR" in [label for label, _ in stage_bars(_as_paper_config(measured))]
