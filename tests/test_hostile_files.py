"""Hostile files read back and written through: run directories, benchmark JSON, frames and
quality files that were tampered with, replaced by special files or symlinks, and writers that
race or run out of room. Each case was once a traceback, a hang, a silently wrong report, a
write outside the output root or the loss of a run; each is now one line naming the file (or
option) and the key, with nothing written where it must not be.
"""

from __future__ import annotations

import json
import os
import shutil
import textwrap
import time
from pathlib import Path

import pytest
from typer.testing import CliRunner

from framework.cli.app import app
from framework.core.errors import ConfigError, LinkbenchError, ResultsError
from framework.harness.gate import reference_cache
from framework.report.load import load
from tests.conftest import CORNELL_BOX

runner = CliRunner()
FAST = 5.0  # seconds: far above what any refusal here takes; a hang or a runaway read exceeds it


def _one_line(error: BaseException) -> str:
    text = str(error)
    assert isinstance(error, LinkbenchError), repr(error)
    assert "\n" not in text and len(text) < 500, text
    return text


def scenario_text(name: str = "h", extra: str = "") -> str:
    return textwrap.dedent(f"""\
        name: {name}
        scene: {CORNELL_BOX}
        axes: {{bins: [16], a_min: [1/4], method: [ar], backend: [reference]}}
        measure: {{warmup: 0, repeats: 2, bounces: 1}}
        """) + extra


@pytest.fixture(scope="module")
def template(tmp_path_factory):
    """One finished run of one point (reference backend), copied by ``run_dir``."""
    base = tmp_path_factory.mktemp("template")
    scenario = base / "s.yaml"
    scenario.write_text(scenario_text())
    result = runner.invoke(app, ["run", str(scenario), "--out", str(base / "run")])
    assert result.exit_code == 0, result.output
    return base


@pytest.fixture
def run_dir(template, tmp_path, monkeypatch):
    monkeypatch.setenv(reference_cache.CACHE_VARIABLE, str(tmp_path / "cache"))
    shutil.copy(template / "s.yaml", tmp_path / "s.yaml")
    shutil.copytree(template / "run", tmp_path / "run")
    return tmp_path / "run"


def point_path(run: Path) -> Path:
    return sorted((run / "points").glob("*.json"))[0]


def edit_json(path: Path, change) -> None:
    document = json.loads(path.read_text())
    change(document)
    path.write_text(json.dumps(document))


def invoke(*args):
    started = time.monotonic()
    result = runner.invoke(app, [str(a) for a in args])
    assert time.monotonic() - started < 60, "took far too long"
    return result


def snapshot(directory: Path) -> dict:
    return {p.relative_to(directory): p.read_bytes() for p in sorted(directory.rglob("*"))
            if p.is_file() and not p.is_symlink()}


# ----- 1: writes through planted symlinks ----------------------------------------------------
def test_a_run_directory_planted_as_a_symlink_is_refused(tmp_path):
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    (tmp_path / "s.yaml").write_text(scenario_text())
    (tmp_path / "results").mkdir()
    (tmp_path / "results" / "run").symlink_to(elsewhere)
    result = invoke("run", tmp_path / "s.yaml", "--out", tmp_path / "results" / "run")
    assert isinstance(result.exception, ResultsError), result.output
    assert "symlink" in _one_line(result.exception)
    assert list(elsewhere.iterdir()) == []


def test_points_planted_as_a_symlink_is_refused_on_resume(run_dir):
    elsewhere = run_dir.parent / "elsewhere"
    shutil.move(run_dir / "points", elsewhere)
    (run_dir / "points").symlink_to(elsewhere)
    before = snapshot(elsewhere)
    result = invoke("run", run_dir.parent / "s.yaml", "--out", run_dir, "--resume")
    assert isinstance(result.exception, ResultsError), result.output
    assert "symlink" in _one_line(result.exception)
    assert snapshot(elsewhere) == before
    assert isinstance(_raises(lambda: load(run_dir)), ResultsError)


def test_an_output_root_that_is_a_symlink_stays_allowed(tmp_path, monkeypatch):
    monkeypatch.setenv(reference_cache.CACHE_VARIABLE, str(tmp_path / "cache"))
    disk = tmp_path / "disk"
    disk.mkdir()
    (tmp_path / "results").symlink_to(disk)
    (tmp_path / "s.yaml").write_text(scenario_text())
    result = invoke("run", tmp_path / "s.yaml", "--out", tmp_path / "results" / "run")
    assert result.exit_code == 0, result.output
    assert (disk / "run" / "manifest.json").is_file()


def test_a_symlink_inside_a_root_is_never_written_through(tmp_path):
    from framework.core.atomic import OutputWriteError, write_file
    root, elsewhere = tmp_path / "run", tmp_path / "elsewhere"
    root.mkdir()
    elsewhere.mkdir()
    (root / "points").symlink_to(elsewhere)
    with pytest.raises(OutputWriteError) as info:
        write_file(root / "points" / "x.json", lambda s: s.write(b"{}"), root=root)
    assert "symlink" in _one_line(info.value)
    assert list(elsewhere.iterdir()) == []


def _raises(call):
    try:
        call()
    except Exception as error:  # noqa: BLE001  (the test inspects what was raised)
        return error
    return None


# ----- 2: report never writes over its own input --------------------------------------------
@pytest.mark.parametrize("target", ["manifest.json", "points/POINT", "results.json"])
def test_report_out_into_its_own_run_is_refused(run_dir, target):
    out = run_dir / target.replace("POINT", point_path(run_dir).name)
    before = snapshot(run_dir)
    result = invoke("report", run_dir, "--out", out)
    assert isinstance(result.exception, ConfigError), result.output
    assert "--out" in _one_line(result.exception) and "input" in str(result.exception)
    assert snapshot(run_dir) == before


def test_report_of_a_benchmark_json_onto_itself_is_refused(tmp_path):
    bench = tmp_path / "b.json"
    bench.write_text(json.dumps(benchmark_document()))
    result = invoke("report", bench, "--out", bench)
    assert isinstance(result.exception, ConfigError), result.output
    assert json.loads(bench.read_text()) == benchmark_document()


def test_plotly_js_onto_the_manifest_is_refused(run_dir):
    before = snapshot(run_dir)
    result = invoke("report", run_dir, "--site", run_dir.parent / "site", "--plotly-js",
                    run_dir / "manifest.json")
    assert isinstance(result.exception, ConfigError), result.output
    assert "--plotly-js" in _one_line(result.exception)
    assert snapshot(run_dir) == before and not (run_dir.parent / "site").exists()


def test_a_site_inside_the_run_directory_is_allowed(run_dir):
    result = invoke("report", run_dir, "--site", run_dir / "site")
    assert result.exit_code == 0, result.output
    assert (run_dir / "site" / "index.html").is_file()


# ----- 3: special files and sizes -------------------------------------------------------------
@pytest.mark.parametrize("victim", ["manifest.json", "point"])
def test_dev_zero_in_place_of_a_file_is_refused_at_once(run_dir, victim):
    path = point_path(run_dir) if victim == "point" else run_dir / "manifest.json"
    path.unlink()
    path.symlink_to("/dev/zero")
    started = time.monotonic()
    error = _raises(lambda: load(run_dir))
    assert time.monotonic() - started < FAST
    assert isinstance(error, ResultsError)
    assert "character device" in _one_line(error) or "symlink out of" in str(error)


@pytest.mark.parametrize("victim", ["manifest.json", "point"])
def test_a_fifo_in_place_of_a_file_never_hangs(run_dir, victim):
    path = point_path(run_dir) if victim == "point" else run_dir / "manifest.json"
    path.unlink()
    os.mkfifo(path)
    started = time.monotonic()
    error = _raises(lambda: load(run_dir))
    assert time.monotonic() - started < FAST
    assert isinstance(error, ResultsError) and "FIFO" in _one_line(error)


def test_a_fifo_frames_json_and_quality_csv_never_hang(run_dir):
    from framework.harness.results.frames import read_results
    from framework.report.quality_times import read_quality
    frames = run_dir.parent / "frames"
    frames.mkdir()
    os.mkfifo(frames / "frames.json")
    os.mkfifo(run_dir.parent / "quality.csv")
    started = time.monotonic()
    for call in (lambda: read_results(frames), lambda: read_quality(run_dir.parent / "quality.csv")):
        assert "FIFO" in _one_line(_raises(call))
    assert time.monotonic() - started < FAST


def test_an_oversized_point_file_is_refused_unread(run_dir, monkeypatch):
    from framework.core import safe_read
    monkeypatch.setattr(safe_read, "MAX_BYTES", 1000)
    error = _raises(lambda: load(run_dir))
    assert isinstance(error, ResultsError) and "at most 1000 bytes" in _one_line(error)


def test_a_point_file_linked_out_of_the_run_is_refused(run_dir):
    outside = run_dir.parent / "outside.json"
    shutil.move(point_path(run_dir), outside)
    (run_dir / "points" / outside.name).symlink_to(outside)
    error = _raises(lambda: load(run_dir))
    assert isinstance(error, ResultsError) and "symlink out of" in _one_line(error)


# ----- 4: tampered run directories ------------------------------------------------------------
MANIFEST_EDITS = {
    "packages [1, 2]": lambda d: d["environment"].__setitem__("packages", [1, 2]),
    "run_id removed": lambda d: d.pop("run_id"),
    "scenario.raw [1]": lambda d: d["scenario"].__setitem__("raw", [1]),
    "switches a list": lambda d: d["environment"].__setitem__("switches", ["x"]),
    "backends a list": lambda d: d["environment"].__setitem__("backends", {"x": {"devices": 1}}),
}
POINT_EDITS = {
    "state.before.cpu 'abc'": lambda d: d["state"]["before"].__setitem__("cpu", "abc"),
    "loadavg text": lambda d: d["state"]["before"]["cpu"].__setitem__("loadavg", "x"),
    "a_min 0": lambda d: d["summary"].__setitem__("a_min", 0),
    "row a_min 0": lambda d: d["rows"][0].__setitem__("a_min", 0),
    "negative ms": lambda d: d["rows"][-1].__setitem__("ms", -11.3),
    "ms 0": lambda d: [r.__setitem__("ms", 0) for r in d["rows"] if r["phase"] == "measure"],
    "NL -5": lambda d: d["summary"].__setitem__("NL", -5),
    "NL 10^30": lambda d: d["summary"].__setitem__("NL", 10 ** 30),
    "bins 17": lambda d: d["summary"].__setitem__("bins", 17),
    "method x": lambda d: d["summary"].__setitem__("method", "x"),
    "push_down 7": lambda d: d["summary"].__setitem__("push_down", 7),
    "MB -1": lambda d: d["summary"].__setitem__("MB", -1.0),
    "measure a list": lambda d: d.__setitem__("measure", [1]),
}


@pytest.mark.parametrize("edit", sorted(MANIFEST_EDITS))
def test_a_tampered_manifest_is_one_line(run_dir, edit):
    edit_json(run_dir / "manifest.json", MANIFEST_EDITS[edit])
    error = _raises(lambda: load(run_dir))
    assert isinstance(error, ResultsError), edit
    assert "manifest.json" in _one_line(error)


@pytest.mark.parametrize("edit", sorted(POINT_EDITS))
def test_a_tampered_point_is_one_line_in_report_and_compare(run_dir, edit):
    path = point_path(run_dir)
    edit_json(path, POINT_EDITS[edit])
    for command in (["report", run_dir], ["compare", run_dir, run_dir]):
        result = invoke(*command)
        assert isinstance(result.exception, ResultsError), (edit, result.output)
        assert path.name in _one_line(result.exception)


def test_amendments_of_numbers_stop_a_resume_with_one_line(run_dir):
    edit_json(run_dir / "manifest.json", lambda d: d.__setitem__("amendments", [1]))
    result = invoke("run", run_dir.parent / "s.yaml", "--out", run_dir, "--resume")
    assert isinstance(result.exception, ResultsError), result.output
    assert "amendments[0]" in _one_line(result.exception)


@pytest.mark.parametrize("text", ["[" * 100000 + "]" * 100000,
                                  '{"schema_version": 6, "summary": ' + "9" * 5000 + "}",
                                  '{"a": NaN, "b": ' + "[" * 70 + "]" * 70 + "}"])
def test_deep_nesting_and_long_integers_are_one_line(run_dir, text):
    point_path(run_dir).write_text(text)
    error = _raises(lambda: load(run_dir))
    assert isinstance(error, ResultsError)
    assert "unreadable point file" in _one_line(error)


def test_a_duplicated_point_file_is_refused_not_pooled(run_dir):
    path = point_path(run_dir)
    shutil.copy(path, path.with_name("copy.json"))
    for command in (["report", run_dir], ["compare", run_dir, run_dir]):
        result = invoke(*command)
        assert isinstance(result.exception, ResultsError), result.output
        assert "again" in _one_line(result.exception)


def test_a_tampered_point_is_set_aside_by_a_resume(run_dir):
    path = point_path(run_dir)
    edit_json(path, POINT_EDITS["negative ms"])
    result = invoke("run", run_dir.parent / "s.yaml", "--out", run_dir, "--resume")
    assert result.exit_code == 0, result.output
    assert f"{path.name} -> {path.name}.corrupt" in result.output
    assert len(load(run_dir).summaries) == 1


# ----- 5: LaTeX -------------------------------------------------------------------------------
def test_latex_escapes_a_backend_name_in_the_caption(run_dir):
    def rename(document):
        for record in [document["summary"], *document["rows"]]:
            record["backend"] = r"\input{/etc/passwd}"
    edit_json(point_path(run_dir), rename)
    result = invoke("report", run_dir, "--format", "latex")
    assert result.exit_code == 0, result.output
    assert r"\input{" not in result.output
    assert r"\textbackslash{}input\{/etc/passwd\}" in result.output


# ----- 6: compare and benchmark JSON ----------------------------------------------------------
def benchmark_document(**extra) -> dict:
    info = {"point": "ar-n16-a1_4-p0", "bins": 16, "a_min": 0.25, "a_min_label": "1/4",
            "method": "ar", "push_down": 0, "backend": "reference", "device": "cpu",
            "device_kind": "cpu", "mode": "staged", "timing": "host_perf_counter",
            "stage_ms": {"link_creation": [1.0, 1.1, 1.2]}, "NP": 10, "NL": 20,
            "NL_before_reduction": 20, "MB": 0.1, "rounds": 2, "peak_bytes": 100,
            "status": "ok"}
    info.update(extra)
    return {"benchmarks": [{"name": "x", "extra_info": info}], "commit_info": {"id": "abc"},
            "machine_info": {"node": "n"}, "datetime": "2026", "version": "5"}


def test_compare_a_run_with_a_benchmark_json_of_no_common_keys(run_dir):
    bench = run_dir.parent / "b.json"
    bench.write_text(json.dumps(benchmark_document(point="other")))
    result = invoke("compare", run_dir, bench)
    assert result.exception is None or isinstance(result.exception, SystemExit), result.output
    assert "only in A" in result.output and "only in B" in result.output


@pytest.mark.parametrize("extra", [{"stage_ms": {"link_creation": ["1", "2"]}},
                                   {"stage_ms": {"link_creation": [-1.0, 1.0]}},
                                   {"bins": "x"}, {"bins": 17}, {"method": ["ar"]},
                                   {"a_min": 0}, {"NL": -3}])
def test_a_malformed_benchmark_json_is_one_line(tmp_path, extra):
    bench = tmp_path / "b.json"
    bench.write_text(json.dumps(benchmark_document(**extra)))
    for command in (["report", bench], ["compare", bench, bench]):
        result = invoke(*command)
        assert isinstance(result.exception, ResultsError), (extra, result.output)
        assert "b.json" in _one_line(result.exception)


def test_a_benchmark_json_with_commit_info_as_text_is_one_line(tmp_path):
    bench = tmp_path / "b.json"
    bench.write_text(json.dumps({**benchmark_document(), "commit_info": "abc"}))
    error = _raises(lambda: load(bench))
    assert isinstance(error, ResultsError) and "commit_info" in _one_line(error)
