"""Commands write where they are asked: ``animate`` its per-frame tables only with
``--results``; ``figure7`` its PNG and report where asked, else into a fresh timestamped
directory under ``results/``, never into the repository's committed ``reports/``."""

from __future__ import annotations

import textwrap

import pytest
from typer.testing import CliRunner

from framework.cli.app import app
from framework.cli.commands.figure7 import figure7_outputs
from framework.cli.options import fresh_results
from framework.core.errors import ConfigError

runner = CliRunner()
TINY_FIGURE7 = ["figure7", "--bins", "4", "--many", "1/16", "--few", "1/4", "--size", "24",
                "--bounces", "1"]
ANIMATION = textwrap.dedent("""\
    name: tiny
    scene: cornell_box
    config: {bins: 4, a_min: 1/4, method: ar, push_down: 0}
    bounces: 1
    render: {width: 8, height: 8}
    animation:
      duration: 1.0
      frames: 2
      playback_fps: 12
      groups:
      - name: lamp
        lights: [ceiling_light]
        path: {type: orbit, centre: [0.5, 0.99, 0.5], radius: 0.1, axis: [0, 1, 0], period: 1.0}
    """)


def test_figure7_without_paths_writes_a_fresh_results_directory(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "reports").mkdir()
    (tmp_path / "reports" / "figure7.md").write_text("committed\n")
    for _ in range(2):  # a second run beside the first is refused nothing
        result = runner.invoke(app, TINY_FIGURE7)
        assert result.exit_code == 0, result.output
    runs = sorted((tmp_path / "results").iterdir())
    assert len(runs) == 2 and all(run.name.startswith("figure7-") for run in runs)
    for run in runs:
        assert sorted(p.name for p in run.iterdir()) == ["figure7.md", "figure7.png"]
        assert "(figure7.png)" in (run / "figure7.md").read_text()
    assert (tmp_path / "reports" / "figure7.md").read_text() == "committed\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["reports", "results"]


def test_figure7_with_out_writes_the_png_alone(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    result = runner.invoke(app, [*TINY_FIGURE7, "--out", "f.png"])
    assert result.exit_code == 0, result.output
    assert sorted(p.name for p in tmp_path.iterdir()) == ["f.png"]
    assert "no report" in result.output


def test_figure7_refuses_a_report_without_its_png(tmp_path):
    with pytest.raises(ConfigError, match="--report.*given with --out"):
        figure7_outputs(None, tmp_path / "r.md")
    assert figure7_outputs(tmp_path / "f.png", None) == (tmp_path / "f.png", None)


def test_fresh_results_never_names_an_existing_directory(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    first = fresh_results("figure7")
    first.mkdir(parents=True)
    second = fresh_results("figure7")
    assert second != first and not second.exists()
    assert second.parent == first.parent and second.name.startswith("figure7-")


def test_animate_without_results_writes_the_animation_alone(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "tiny.yaml").write_text(ANIMATION)
    result = runner.invoke(app, ["animate", "tiny.yaml", "--out", "a.gif", "--warmup", "0"])
    assert result.exit_code == 0, result.output
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.gif", "tiny.yaml"]
    assert "per-frame tables not written" in result.output and "fps: median" in result.output
