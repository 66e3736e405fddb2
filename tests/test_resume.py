"""Resume integrity: a changed scenario is refused, corrupt point files are set aside and
measured again, an interrupted sweep says how to continue, hand-edited files are clear errors."""

from __future__ import annotations

import json
import textwrap

import pytest
from typer.testing import CliRunner

from framework.cli.app import app
from framework.cli.commands.run import INTERRUPTED, resume_command
from framework.core.errors import ResultsError
from framework.harness.gate import reference_cache
from framework.harness.results.directory import RunDirectory
from tests.conftest import CORNELL_BOX

runner = CliRunner()


@pytest.fixture(autouse=True)
def _cache(tmp_path, monkeypatch):
    monkeypatch.setenv(reference_cache.CACHE_VARIABLE, str(tmp_path / "cache"))


def _scenario(tmp_path, repeats: int = 2, a_min: str = "[1/4, 1/16]"):
    path = tmp_path / "s.yaml"
    path.write_text(textwrap.dedent(f"""\
        name: s
        scene: {CORNELL_BOX}
        axes: {{bins: [16], a_min: {a_min}, method: [ar], backend: [reference]}}
        measure: {{warmup: 0, repeats: {repeats}}}
        """))
    return path


def _run(*args):
    return runner.invoke(app, ["run", *map(str, args)])


def _snapshot(directory):
    return {p.relative_to(directory): p.read_bytes() for p in sorted(directory.rglob("*"))
            if p.is_file()}


def test_a_truncated_point_file_is_set_aside_and_measured_again(tmp_path):
    out = tmp_path / "run"
    assert _run(_scenario(tmp_path), "--out", out).exit_code == 0
    victim = sorted((out / "points").glob("*.json"))[0]
    data = victim.read_bytes()
    victim.write_bytes(data[:len(data) // 2])
    result = _run(_scenario(tmp_path), "--out", out, "--resume")
    assert result.exit_code == 0, result.output
    assert f"{victim.name} -> {victim.name}.corrupt" in result.output
    assert "measured again" in result.output and "1 of 2 points done" in result.output
    assert (out / "points" / f"{victim.name}.corrupt").read_bytes() == data[:len(data) // 2]
    run = RunDirectory(out)
    assert len(run.point_files()) == 2  # every point file valid
    assert len(run.read_points()[1]) == 2


@pytest.mark.parametrize("change, named", [
    ({"repeats": 5}, "measure.repeats: 2 -> 5"),
    ({"a_min": "[1/4, 1/16, 1/64]"}, "points added: ar-n16-a1_64-p0 reference all"),
])
def test_a_resume_with_a_changed_scenario_is_refused_and_changes_nothing(tmp_path, change, named):
    out = tmp_path / "run"
    assert _run(_scenario(tmp_path), "--out", out).exit_code == 0
    before = _snapshot(out)
    result = _run(_scenario(tmp_path, **change), "--out", out, "--resume")
    assert isinstance(result.exception, ResultsError), result.output
    assert named in str(result.exception) and "refusing to resume" in str(result.exception)
    assert _snapshot(out) == before


def test_added_points_are_accepted_with_add_points_and_recorded(tmp_path):
    out = tmp_path / "run"
    assert _run(_scenario(tmp_path), "--out", out).exit_code == 0
    result = _run(_scenario(tmp_path, repeats=3, a_min="[1/4, 1/16, 1/64]"), "--out", out,
                  "--resume", "--add-points")
    assert result.exit_code == 0, result.output
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["amendments"][-1]["added"] == ["ar-n16-a1_64-p0 reference all"]
    points = {p.summary["point"]: p for p in RunDirectory(out).point_files()}
    assert points["ar-n16-a1_64-p0"].measure["repeats"] == 3
    assert points["ar-n16-a1_4-p0"].measure["repeats"] == 2
    again = _run(_scenario(tmp_path, repeats=3, a_min="[1/4, 1/16, 1/64]"), "--out", out,
                 "--resume")
    assert again.exit_code == 0 and "3 of 3 points done" in again.output


def test_ctrl_c_writes_what_finished_and_prints_the_resume_command(tmp_path, monkeypatch):
    from framework.harness.sweep.runner import Sweep
    original = Sweep.run_job
    calls = []

    def interrupted(self, job):
        if calls:
            raise KeyboardInterrupt
        calls.append(job)
        return original(self, job)

    monkeypatch.setattr(Sweep, "run_job", interrupted)
    out = tmp_path / "run"
    result = _run(_scenario(tmp_path), "--out", out)
    assert result.exit_code == INTERRUPTED
    assert "interrupted: 1 of 2 points written" in result.output
    assert "--resume" in result.output and str(out) in result.output
    assert len(RunDirectory(out).read_points()[1]) == 1 and (out / "summary.csv").exists()


def test_resume_command_adds_what_is_missing():
    assert resume_command(["run", "s.yaml"], "out") == "linkbench run s.yaml --out out --resume"
    assert resume_command(["run", "s.yaml", "-o", "x", "--resume"], "x") == \
        "linkbench run s.yaml -o x --resume"


@pytest.mark.parametrize("edit, message", [
    (lambda d: d["summary"].update(NL="many"), "summary[0].NL: got 'many', expected int"),
    (lambda d: d["rows"][0].update(ms=None), "rows[0].ms: got None, expected a value"),
    (lambda d: d["summary"].update(status="fine"), "summary.status: got 'fine'"),
    (lambda d: d.update(rows={"a": 1}), "rows: got dict, expected a list"),
])
def test_hand_edited_point_files_name_the_file_and_key(tmp_path, edit, message):
    out = tmp_path / "run"
    assert _run(_scenario(tmp_path), "--out", out).exit_code == 0
    path = sorted((out / "points").glob("*.json"))[0]
    document = json.loads(path.read_text())
    edit(document)
    path.write_text(json.dumps(document))
    with pytest.raises(ResultsError) as error:
        RunDirectory(out).read_points()
    assert str(path) in str(error.value) and message in str(error.value)
    assert "\n" not in str(error.value)


def test_non_utf8_manifest_and_point_files_are_one_line_errors(tmp_path):
    out = tmp_path / "run"
    assert _run(_scenario(tmp_path), "--out", out).exit_code == 0
    path = sorted((out / "points").glob("*.json"))[0]
    path.write_bytes(b'{"schema_version": 4, "x": "\xff\xfe"}')
    with pytest.raises(ResultsError, match="unreadable point file .UnicodeDecodeError"):
        RunDirectory(out).read_points()
    (out / "manifest.json").write_bytes(b"\xff\xfe{}")
    with pytest.raises(ResultsError, match="manifest.json: unreadable manifest"):
        RunDirectory(out).manifest()
    (out / "manifest.json").write_text(json.dumps({"schema_version": 4, "run_id": 7}))
    with pytest.raises(ResultsError, match="run_id: got int, expected str"):
        RunDirectory(out).manifest()
