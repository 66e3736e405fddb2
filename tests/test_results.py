"""Results are written atomically, never overwritten, resumable, and checked when read."""

from __future__ import annotations

import json

import pytest

from framework.core.errors import ResultsError
from framework.harness.results.directory import SCHEMA_VERSION, RunDirectory, write_atomic


def test_write_atomic_refuses_to_overwrite(tmp_path):
    path = tmp_path / "a.txt"
    write_atomic(path, "one", overwrite=False)
    with pytest.raises(FileExistsError):
        write_atomic(path, "two", overwrite=False)
    assert path.read_text() == "one"
    assert [p.name for p in tmp_path.iterdir()] == ["a.txt"]


def test_run_directory_refuses_a_used_directory(tmp_path):
    (tmp_path / "old.txt").write_text("x")
    with pytest.raises(ResultsError, match="--resume"):
        RunDirectory(tmp_path).create({"run_id": "r"})


def test_malformed_results_give_clear_errors(tmp_path):
    run = RunDirectory(tmp_path / "run")
    with pytest.raises(ResultsError, match="no manifest.json"):
        run.manifest()
    run.create({"run_id": "r"})
    (run.path / "points" / "bad.json").write_text("{not json")
    with pytest.raises(ResultsError, match="bad.json: unreadable"):
        run.read_points()
    (run.path / "points" / "bad.json").write_text(json.dumps(
        {"schema_version": SCHEMA_VERSION, "summary": {"run_id": "r"}, "rows": []}))
    with pytest.raises(ResultsError, match="lacks columns"):
        run.read_points()
    (run.path / "manifest.json").write_text(json.dumps({"schema_version": 99}))
    with pytest.raises(ResultsError, match="schema_version 99"):
        run.manifest()


def test_a_run_of_the_previous_schema_is_read_but_not_resumed(tmp_path):
    from framework.harness.results.records import SUMMARY_TYPES
    from framework.harness.results.directory import SUMMARY_COLUMNS, summary_columns

    run = RunDirectory(tmp_path / "run")
    run.create({"run_id": "r"})
    (run.path / "manifest.json").write_text(json.dumps({"schema_version": 2, "run_id": "r"}))
    old_summary = {column: "x" if SUMMARY_TYPES[column][0] == (str,) else 1
                   for column in summary_columns(2)}
    old_summary.update(status="ok", bins=16, method="ar")  # a configuration linkbench runs
    assert "lc_peak_bytes" in SUMMARY_COLUMNS and "lc_peak_bytes" not in old_summary
    (run.path / "points" / "p.json").write_text(json.dumps(
        {"schema_version": 2, "summary": old_summary, "rows": []}))
    _, summaries = run.read_points()
    assert summaries["lc_peak_bytes"].isna().all() and (summaries["NL"] == 1).all()
    with pytest.raises(ResultsError, match="can be reported but not resumed"):
        run.check_resumable()
