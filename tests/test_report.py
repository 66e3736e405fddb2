"""Reports and comparisons from small run directories made with the CLI on the reference."""

from __future__ import annotations

import io
import json
import shutil
import textwrap

import pandas as pd
import pytest
from typer.testing import CliRunner

from framework.cli.app import app
from framework.core.errors import ConfigError, ResultsError
from framework.report import compare_runs, load
from framework.report.compare import judge
from framework.report.significance import mann_whitney_p, ratio_interval, smallest_p
from framework.report.stats import derived, stage_stats
from tests.conftest import CORNELL_BOX

runner = CliRunner()
PNG_LIMIT = 150 * 1024


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    """4 points: (16 bins, 1/4) and (64 bins, 1/16, a row of the paper), AR and IV."""
    root = tmp_path_factory.mktemp("report")
    scenario = root / "tiny.yaml"
    scenario.write_text(textwrap.dedent(f"""\
        name: tiny
        scene: {CORNELL_BOX}
        axes: {{bins: [16, 64], a_min: [1/4, 1/16], method: [ar, iv], backend: [reference]}}
        zip: [[bins, a_min]]
        measure: {{modes: [staged, fast], warmup: 0, repeats: 5, bounces: 2}}
        """))
    out = root / "run"
    result = runner.invoke(app, ["run", str(scenario), "--out", str(out)])
    assert result.exit_code == 0, result.output
    return out


def _report(*args):
    return runner.invoke(app, ["report", *map(str, args)])


def _copy_with(run_dir, tmp_path, change):
    """A copy of the run whose point files are passed through ``change(document)``."""
    copy = tmp_path / "copy"
    shutil.copytree(run_dir, copy)
    for path in (copy / "points").glob("*.json"):
        document = json.loads(path.read_text())
        change(document)
        path.write_text(json.dumps(document))
    return copy


def test_table1_markdown_puts_the_paper_beside_ours(run_dir):
    result = _report(run_dir, "--table", "1")
    assert result.exit_code == 0, result.output
    text = result.output
    assert "## reference on cpu" in text and "- Command: `" in text
    assert "| 64 | 1/16 | GTX 260 | 528 | 0.52 | - | 13.0k |" in text
    assert "ours / GTX 260" in text and "Across backends" in text
    assert "AR Mlinks/s" in text and "Missing" not in text


def test_table1_csv_has_our_counts_and_ratios(run_dir, tmp_path):
    out = tmp_path / "t1.csv"
    assert _report(run_dir, "--table", "1", "--format", "csv", "--out", out).exit_code == 0
    table = pd.read_csv(out)
    summary = pd.read_csv(run_dir / "summary.csv")
    ar64 = summary[(summary["bins"] == 64) & (summary["method"] == "ar")].iloc[0]
    rows = table[table["bins"] == 64].set_index("row")
    assert rows.loc["ours", "AR NL"] == ar64["NL"] and rows.loc["GTX 260", "NP"] == 528
    assert 0 < rows.loc["ours", "AR sparse MB"] == pytest.approx(ar64["light_MB_sparse"], rel=1e-5)
    assert rows.loc["ours / GTX 260", "NP"] == pytest.approx(ar64["NP"] / 528, rel=1e-5)  # 6 digits
    lc = rows.loc["ours", "AR LC"]
    rate = ar64["NL"] / (lc * 1e-3) / 1e6
    assert rows.loc["ours", "AR Mlinks/s"] == pytest.approx(rate, rel=1e-5)
    assert rows.loc["ours", "IV IT2"] > 0 and pd.isna(rows.loc["ours", "IV IT3"])
    assert (table[table["bins"] == 16]["row"] == "ours").all()  # no paper row for 16 bins


def test_table2_and_other_formats(run_dir):
    text = _report(run_dir, "--table", "2").output
    assert "| Total |" in text and "Light: 2 bounces (IT2)" in text
    write_minimum = next(line for line in text.splitlines() if "write minimum" in line)
    assert write_minimum.split("|")[2].strip() == "-"  # AR has no reduction
    assert "<table" in _report(run_dir, "--table", "2", "--format", "html").output
    assert "\\begin{tabular}" in _report(run_dir, "--format", "latex").output
    stats = pd.read_csv(io.StringIO(_report(run_dir, "--table", "stats", "--format", "csv").output))
    assert {"median_ms", "min_ms", "iqr_ms", "rel_iqr", "timing"} <= set(stats.columns)
    assert (stats["min_ms"] <= stats["median_ms"]).all()


def test_site_writes_tables_plots_and_a_page(run_dir, tmp_path):
    site = tmp_path / "site"
    result = _report(run_dir, "--site", site)
    assert result.exit_code == 0, result.output
    for name in ("table1.md", "table2.md", "table1.csv", "stats.csv", "index.html"):
        assert (site / name).stat().st_size > 0
    for name in ("links_per_second.png", "stages.png"):
        data = (site / name).read_bytes()
        assert data.startswith(b"\x89PNG") and len(data) < PNG_LIMIT
    page = (site / "index.html").read_text()
    assert "links_per_second.png" in page and "<table" in page
    derived_csv = pd.read_csv(site / "derived.csv")
    assert list(derived_csv.columns[:3]) == ["backend", "device", "bins"]
    assert "all" not in set(derived_csv["backend"])
    assert "![links per second](links_per_second.png)" in (site / "table1.md").read_text()


def test_derived_figures_and_roofline():
    base = {"point": "p", "bins": 64, "a_min": 0.0625, "a_min_label": "1/16", "method": "ar",
            "push_down": 0, "backend": "b", "device": "cpu", "timing": "host_perf_counter"}
    rows = pd.DataFrame([
        {**base, "mode": "probe", "phase": "probe", "repetition": 0, "stage": "copy",
         "ms": 100.0, "bytes": 1e9},
        {**base, "mode": "probe", "phase": "probe", "repetition": 1, "stage": "copy",
         "ms": 200.0, "bytes": 1e9},
        *[{**base, "mode": "fast", "phase": "measure", "repetition": i, "stage": "link_creation",
           "ms": ms, "bytes": 2e7} for i, ms in enumerate([10.0, 20.0, 30.0])]])
    summaries = pd.DataFrame([{"point": "p", "backend": "b", "device": "cpu", "NL": 1e5,
                               "MB": 1.0, "peak_bytes": 4e6, "lc_peak_bytes": 3e6,
                               "status": "ok"}])
    table = derived(rows, summaries, stage_stats(rows)).iloc[0]
    assert table["LC_ms"] == 20.0 and table["LC_min_ms"] == 10.0
    assert table["LC_rel_iqr"] == pytest.approx(10.0 / 20.0)
    assert table["links_per_s"] == pytest.approx(5e6)
    assert table["copy_GBps"] == pytest.approx(10.0)  # the fastest probe: 1e9 B in 100 ms
    assert table["moved_GBps"] == pytest.approx(1.0) and table["roofline"] == pytest.approx(0.1)
    assert table["bytes_per_link"] == pytest.approx(40.0)
    assert table["lc_bytes_per_link"] == pytest.approx(30.0)
    assert table["floor_bytes_per_link"] == pytest.approx(32.0 + 2 ** 20 / 1e5)


def test_compare_detects_a_synthetic_regression(run_dir, tmp_path):
    same = runner.invoke(app, ["compare", str(run_dir), str(run_dir)])
    assert same.exit_code == 0, same.output
    assert "0 slower" in same.output

    def slow_oracle(document):
        for row in document["rows"]:
            row["ms"] *= 3.0 if row["stage"] == "oracle" else 1.0
    slower = _copy_with(run_dir, tmp_path, slow_oracle)
    result = runner.invoke(app, ["compare", str(run_dir), str(slower)])
    assert result.exit_code == 1, result.output
    assert "REGRESSION" in result.output and "| oracle |" in result.output
    back = runner.invoke(app, ["compare", str(slower), str(run_dir)])
    assert back.exit_code == 0 and "slower" in back.output and "faster |" in back.output


def test_compare_fails_on_a_broken_point(run_dir, tmp_path):
    def break_it(document):
        document["summary"]["status"] = "mismatch"
    broken = _copy_with(run_dir, tmp_path, break_it)
    result = compare_runs(load(run_dir), load(broken), stages=["link_creation"])
    assert result.failed and len(result.broken) == 4 and len(result.regressions) == 0


def _judged(a, b, threshold=0.05):
    stats = {"n_a": len(a), "n_b": len(b), "ratio": sorted(b)[len(b) // 2] / sorted(a)[len(a) // 2],
             "p": mann_whitney_p(a, b), "decidable": smallest_p(len(a), len(b)) <= 0.05,
             **dict(zip(("ratio_low", "ratio_high"), ratio_interval(a, b, 0.05)))}
    return judge(pd.DataFrame([stats]), threshold).iloc[0]


def test_verdicts_come_from_the_rank_test_and_the_threshold():
    a = [10.0, 10.5, 9.8, 10.2, 10.1]
    assert _judged(a, [v * 1.2 for v in a])["verdict"] == "slower"
    assert _judged(a, [v / 1.2 for v in a])["verdict"] == "faster"
    assert _judged(a, [v * 1.2 for v in a], threshold=0.25)["verdict"] == "same"
    # 20 % slower in the median, but the samples overlap: the test cannot tell
    noisy = _judged(a, [12.0, 9.0, 12.5, 9.5, 13.0])
    assert noisy["verdict"] == "undecided" and "not significant" in noisy["note"]
    few = _judged(a[:3], [v * 1.5 for v in a[:3]])
    assert few["verdict"] == "undecided" and "4 each would do" in few["note"]


def test_partial_run_reports_what_finished_and_what_is_missing(run_dir, tmp_path):
    partial = tmp_path / "partial"
    shutil.copytree(run_dir, partial)
    next((partial / "points").glob("*iv-n16*.json")).unlink()
    result = _report(partial, "--table", "1")
    assert result.exit_code == 0, result.output
    missing = "Missing (interrupted run, not measured): 1: reference:cpu iv-n16-a1_4-p0"
    assert missing in result.output
    assert "3 finished" in result.output


@pytest.mark.parametrize("damage, message", [
    (lambda d: (d / "manifest.json").unlink(), "no manifest.json"),
    (lambda d: (d / "manifest.json").write_text('{"schema_version": 1}'), "schema_version 1"),
    (lambda d: next((d / "points").glob("*.json")).write_text("{"), "unreadable point file"),
    (lambda d: [p.unlink() for p in (d / "points").glob("*.json")], "no finished point"),
])
def test_malformed_run_directories_give_clear_errors(run_dir, tmp_path, damage, message):
    bad = tmp_path / "bad"
    shutil.copytree(run_dir, bad)
    damage(bad)
    result = _report(bad)
    assert isinstance(result.exception, ResultsError), result.output
    assert message in str(result.exception) and str(bad) in str(result.exception)


def _benchmark_json(path, extra):
    path.write_text(json.dumps({"machine_info": {"node": "n", "python_version": "3"},
                                "commit_info": {"id": "c"}, "datetime": "d", "version": "5",
                                "benchmarks": [{"name": "test_link_creation[x]",
                                                "extra_info": extra}]}))
    return path


def test_pytest_benchmark_json_is_reported(tmp_path):
    extra = {"point": "ar-n64-a1_16-p0", "bins": 64, "a_min": 1 / 16, "a_min_label": "1/16",
             "method": "ar", "push_down": 0, "backend": "reference", "device": "cpu",
             "device_kind": "cpu", "mode": "fast", "timing": "host_perf_counter",
             "stage_ms": {"link_creation": [50.0, 40.0, 60.0]}, "NP": 560, "NL": 13844,
             "NL_before_reduction": 13844, "MB": 0.55, "rounds": 5, "peak_bytes": None,
             "status": "ok"}
    result = _report(_benchmark_json(tmp_path / "bench.json", extra), "--table", "1")
    assert result.exit_code == 0, result.output
    assert "| 64 | 1/16 | ours | 560 | 0.55 | 13.8k | 50.0 |" in result.output
    del extra["stage_ms"]
    bad = _report(_benchmark_json(tmp_path / "bad.json", extra))
    assert isinstance(bad.exception, ResultsError) and "lacks ['stage_ms']" in str(bad.exception)
    (tmp_path / "other.json").write_text("{}")
    other = _report(tmp_path / "other.json")
    assert isinstance(other.exception, ResultsError)
    assert "no 'benchmarks' list" in str(other.exception)


def test_failed_points_are_reported_not_hidden(run_dir, tmp_path):
    def fail_iv(document):
        if document["summary"]["method"] == "iv":
            document["summary"].update(status="error", notes="RuntimeError: gather failed")
            document["rows"] = []
    failed = _copy_with(run_dir, tmp_path, fail_iv)
    for table in ("1", "2", "derived"):
        result = _report(failed, "--table", table)
        assert result.exit_code == 0, result.output
        assert "Failed: reference:cpu iv-n16-a1_4-p0: error RuntimeError: gather failed" \
            in result.output


def test_unknown_table_or_format_is_a_clear_error(run_dir):
    for option, value in (("--table", "3"), ("--format", "pdf")):
        result = _report(run_dir, option, value)
        assert isinstance(result.exception, ConfigError) and result.exception.key == option
