"""Property-based fuzzing of what linkbench reads back: run directories whose manifest and
point files were tampered with, replaced by special files or symlinks, benchmark JSON, and
frames and quality files.

Each example must end in a report (and a comparison) whose times are finite and positive, or
in one line of linkbench's own errors: never another exception, a hang, or a read of a device.
Derandomized like ``tests/test_fuzz_inputs.py``; ``LINKBENCH_FUZZ_EXAMPLES`` scales it.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import tempfile
from pathlib import Path

import pytest

hypothesis = pytest.importorskip("hypothesis", reason="hypothesis (the test extra) is not installed")
from hypothesis import given  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from framework.harness.results.frames import read_results  # noqa: E402
from framework.report import compare_runs  # noqa: E402
from framework.report.load import load  # noqa: E402
from framework.report.quality_times import read_quality  # noqa: E402
from framework.report.formats import format_table  # noqa: E402
from framework.report.site import build_table  # noqa: E402
from tests.test_fuzz_inputs import HOSTILE, fuzz, mutated, outcome  # noqa: E402
from tests.test_hostile_files import benchmark_document, template  # noqa: E402,F401

KINDS = ("fifo", "dev_zero", "link_out", "directory", "empty", "truncated", "garbage", "deep")


@pytest.fixture(scope="module")
def scratch(tmp_path_factory):
    return tmp_path_factory.mktemp("fuzz-read")


def fresh_run(template: Path, scratch: Path) -> Path:  # noqa: F811
    """A copy of the template run in a new directory under ``scratch``."""
    run = Path(tempfile.mkdtemp(dir=scratch)) / "run"
    shutil.copytree(template / "run", run)
    return run


def reported(run: Path):
    """Loads, renders Tables 1 and 2 in Markdown and LaTeX and compares the run with itself;
    where all of it succeeds, every measured time is finite and positive."""
    m = load(run)
    for table in ("1", "2"):
        for fmt in ("md", "latex"):
            format_table(build_table(m, table), m, fmt)
    compare_runs(m, m)
    measured = m.rows[m.rows["phase"] == "measure"]["ms"]
    assert all(math.isfinite(v) and v > 0 for v in measured)
    return m


def _points(run: Path) -> list[Path]:
    return sorted((run / "points").glob("*.json"))


@fuzz(150)
@given(st.data())
def test_tampered_manifests_report_or_fail_in_one_line(template, scratch, data):  # noqa: F811
    run = fresh_run(template, scratch)
    manifest = json.loads((run / "manifest.json").read_text())
    (run / "manifest.json").write_text(json.dumps(data.draw(mutated(manifest))))
    outcome(reported, run)


@fuzz(250)
@given(st.data())
def test_tampered_points_report_or_fail_in_one_line(template, scratch, data):  # noqa: F811
    run = fresh_run(template, scratch)
    path = _points(run)[0]
    point = json.loads(path.read_text())
    path.write_text(json.dumps(data.draw(mutated(point))))
    outcome(reported, run)


def _replace(path: Path, kind: str, outside: Path) -> None:
    """Puts a special file, a link or a damaged copy where ``path`` was."""
    original = path.read_bytes() if path.is_file() else b"{}"
    if path.is_file() or path.is_symlink():
        path.unlink()
    if kind == "fifo":
        os.mkfifo(path)
    elif kind == "dev_zero":
        path.symlink_to("/dev/zero")
    elif kind == "link_out":
        outside.write_bytes(original)
        path.symlink_to(outside)
    elif kind == "directory":
        path.mkdir()
    elif kind == "truncated":
        path.write_bytes(original[:len(original) // 2])
    elif kind == "garbage":
        path.write_bytes(bytes(range(256)) * 4)
    elif kind == "deep":
        path.write_text("[" * 50000 + "]" * 50000)
    else:
        path.write_bytes(b"")


@fuzz(60)
@given(st.sampled_from(["manifest.json", "point", "points"]), st.sampled_from(KINDS))
def test_special_files_in_a_run_never_hang_or_trace(template, scratch, victim, kind):  # noqa: F811
    run = fresh_run(template, scratch)
    target = _points(run)[0] if victim == "point" else run / victim
    if victim == "points":
        shutil.rmtree(target)
    _replace(target, kind, run.parent / "outside.json")
    result = outcome(reported, run)
    if kind in ("fifo", "dev_zero", "link_out", "directory", "garbage", "deep", "empty"):
        assert result is None, (victim, kind)


@fuzz(40)
@given(st.sampled_from(KINDS))
def test_special_frames_and_quality_files_never_hang_or_trace(scratch, kind):
    folder = Path(tempfile.mkdtemp(dir=scratch))
    (folder / "frames").mkdir()
    for path in (folder / "frames" / "frames.json", folder / "quality.csv"):
        path.write_text("bounces,method\n1,ar\n" if path.suffix == ".csv" else "{}")
        _replace(path, kind, folder / f"outside{path.suffix}")
    assert outcome(read_results, folder / "frames") is None
    assert outcome(read_quality, folder / "quality.csv") is None


@fuzz(150)
@given(st.data())
def test_tampered_benchmark_json_reports_or_fails_in_one_line(scratch, data):
    path = Path(tempfile.mkdtemp(dir=scratch)) / "b.json"
    document = data.draw(mutated(benchmark_document()))
    if data.draw(st.booleans()):  # hostile samples where the times are
        samples = data.draw(st.lists(HOSTILE, max_size=3))
        try:
            document["benchmarks"][0]["extra_info"]["stage_ms"] = {"link_creation": samples}
        except (KeyError, IndexError, TypeError):
            pass  # the mutation took that path away
    path.write_text(json.dumps(document))
    outcome(reported, path)
