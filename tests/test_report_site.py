"""The report site with frame rates and one shared compressed plotly.js: written from real runs
(a tiny sweep and a tiny animation on the reference), drawn in a headless browser."""

from __future__ import annotations

import re
import shutil
import subprocess

import pytest
import yaml
from typer.testing import CliRunner

from framework.cli.app import app
from framework.core.errors import ConfigError, ResultsError
from framework.harness.sweep.scenario import shipped_scenarios
from tests.conftest import CORNELL_BOX

runner = CliRunner()
SWEEP = f"""\
name: tiny
scene: {CORNELL_BOX}
axes: {{bins: [16], a_min: [1/8], method: [ar], backend: [reference]}}
measure: {{modes: [staged], warmup: 0, repeats: 1, bounces: 1}}
"""


def _tiny_animation(path):
    """The shipped dynamic scene at 16 bins, A_min 1/8, no push-down, 3 frames."""
    document = yaml.safe_load(shipped_scenarios()["dynamic"].read_text())
    document["scene"] = str(CORNELL_BOX)
    document["config"].update(bins=16, a_min="1/8", push_down=0)
    document["animation"]["frames"] = 3
    path.write_text(yaml.safe_dump(document))
    return path


@pytest.fixture(scope="module")
def shared_site(tmp_path_factory):
    """(site directory, shared plotly.js path) of a sweep and an animation."""
    pytest.importorskip("plotly", reason="plotly is not installed (the report extra)")
    root = tmp_path_factory.mktemp("shared")
    (root / "tiny.yaml").write_text(SWEEP)
    assert runner.invoke(app, ["run", str(root / "tiny.yaml"), "--out", str(root / "run")]
                         ).exit_code == 0
    animated = runner.invoke(app, ["animate", str(_tiny_animation(root / "anim.yaml")),
                                   "--out", str(root / "a.gif"), "--size", "32x32",
                                   "--results", str(root / "frames"), "--warmup", "0"])
    assert animated.exit_code == 0, animated.output
    shared = root / "reports" / "plotly.gz.js"
    site = root / "reports" / "cpu"
    result = runner.invoke(app, ["report", str(root / "run"), "--site", str(site), "--frames",
                                 str(root / "frames"), "--plotly-js", str(shared)])
    assert result.exit_code == 0, result.output
    return site, shared


def test_the_page_loads_the_shared_copy_by_a_relative_path(shared_site):
    site, shared = shared_site
    page = (site / "index.html").read_text()
    assert "<script src='../plotly.gz.js'></script>" in page
    assert len(page) < 500_000  # not the 4.8 MB of plotly.js inline
    assert 1_000_000 < shared.stat().st_size < 3_000_000
    assert "Frame rate" in page and "GTX 260 (paper): 30-40 fps" in page
    frames = (site / "frames.csv").read_text().splitlines()
    assert len(frames) == 2 and "fps median" in frames[0] and "reference:cpu dynamic" in frames[1]


def test_frames_and_plotly_js_need_a_site(shared_site, tmp_path):
    site, _ = shared_site
    run = site.parent.parent / "run"
    result = runner.invoke(app, ["report", str(run), "--frames", str(tmp_path)])
    assert isinstance(result.exception, ConfigError) and "--site" in str(result.exception)


def test_a_directory_without_frames_is_named(shared_site, tmp_path):
    run = shared_site[0].parent.parent / "run"
    result = runner.invoke(app, ["report", str(run), "--site", str(tmp_path / "s"),
                                 "--frames", str(tmp_path)])
    assert isinstance(result.exception, ResultsError), result.output
    assert "frames.json: missing" in str(result.exception)
    assert str(tmp_path) in str(result.exception)
    assert not (tmp_path / "s").exists()  # nothing written before the frames were read


def test_every_chart_is_drawn_in_a_headless_browser(shared_site):
    browser = next((shutil.which(n) for n in ("chromium", "chromium-browser") if shutil.which(n)),
                   None)
    if browser is None:
        pytest.skip("no chromium installed (Debian's chromium package) to draw the charts")
    site, _ = shared_site
    done = subprocess.run([browser, "--headless", "--no-sandbox", "--disable-gpu",
                           "--virtual-time-budget=15000", "--enable-logging=stderr", "--v=0",
                           "--dump-dom", (site / "index.html").as_uri()],
                          capture_output=True, text=True, timeout=120)
    drawn = set(re.findall(r"id=\"(linkbench-chart-\d+)\"[^>]*class=\"[^\"]*js-plotly-plot",
                           done.stdout))
    assert drawn == {f"linkbench-chart-{i}" for i in range(3)}, done.stderr[-2000:]
    errors = [line for line in done.stderr.splitlines()
              if "CONSOLE" in line and ("Error" in line or "ERROR" in line)]
    assert errors == []


def test_quality_is_set_against_the_runs_times(shared_site, tmp_path):
    from framework.report import load
    from framework.report.quality_times import quality_times, read_quality
    from framework.report.tables import _per_method

    run = load(shared_site[0].parent.parent / "run")
    quality = tmp_path / "quality.csv"
    quality.write_text("bounces,method,bins,a_min,push_down,error,bias\n"
                       "1,ar,16,0.125,0,0.08,0.07\n"   # measured: LC and one bounce
                       "3,ar,16,0.125,0,0.07,0.06\n"   # the run timed one bounce only
                       "1,ar,64,0.125,0,0.05,0.04\n"   # a configuration the run lacks
                       "1,iv,16,0.125,0,0.06,0.05\n")  # nor IV
    joined = quality_times(run, read_quality(quality))
    per = _per_method(run).iloc[0]
    assert len(joined) == 1
    row = joined.iloc[0]
    assert (row["target"], row["K"], row["error"]) == ("reference:cpu", 1, 0.08)
    assert row["LC ms"] == per["LC"] and row["frame ms"] == per["LC"] + per["IT1"]
    site = tmp_path / "site"
    result = runner.invoke(app, ["report", str(shared_site[0].parent.parent / "run"), "--site",
                                 str(site), "--quality", str(quality)])
    assert result.exit_code == 0, result.output
    assert "Quality against time" in (site / "index.html").read_text()
    assert (site / "quality_times.csv").read_text().count("\n") == 2


def test_a_quality_file_without_its_columns_is_named(tmp_path):
    from framework.report.quality_times import read_quality

    bad = tmp_path / "quality.csv"
    bad.write_text("method,bins\nar,16\n")
    with pytest.raises(ResultsError, match=r"quality.csv: columns: missing \['bounces'"):
        read_quality(bad)


def test_animate_results_report_their_frame_rates_alone(tmp_path):
    """``linkbench report FRAMES [--frames MORE]``: one row per animate results directory, as
    markdown and CSV, the same rows a site's frames.csv holds; a site or another format is
    refused, naming the option."""
    for name in ("one", "two"):
        animated = runner.invoke(app, ["animate", str(_tiny_animation(tmp_path / "anim.yaml")),
                                       "--out", str(tmp_path / f"{name}.gif"), "--size", "32x32",
                                       "--results", str(tmp_path / name), "--warmup", "0"])
        assert animated.exit_code == 0, animated.output
    both = ["report", str(tmp_path / "one"), "--frames", str(tmp_path / "two")]
    text = runner.invoke(app, both)
    assert text.exit_code == 0, text.output
    assert "| reference:cpu dynamic |" in text.output and "fps median" in text.output
    csv = runner.invoke(app, [*both, "--format", "csv", "--out", str(tmp_path / "f.csv")])
    assert csv.exit_code == 0, csv.output
    rows = (tmp_path / "f.csv").read_text().splitlines()
    assert len(rows) == 3 and "fps median" in rows[0]
    refused = runner.invoke(app, [*both, "--format", "latex"])
    assert isinstance(refused.exception, ConfigError) and "--format" in str(refused.exception)
    refused = runner.invoke(app, [*both, "--site", str(tmp_path / "s")])
    assert isinstance(refused.exception, ConfigError) and "--site" in str(refused.exception)
    assert not (tmp_path / "s").exists()
