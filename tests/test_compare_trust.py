"""compare decides from the samples: identical runs pass, a slowdown fails, differences between
the runs' settings are named, and bad input is an error."""

from __future__ import annotations

import json
import shutil
import textwrap

import numpy as np
import pytest
from typer.testing import CliRunner

from framework.cli.app import app
from framework.core.errors import ConfigError, ResultsError
from framework.harness.gate import reference_cache
from framework.report import compare_runs, load
from tests.conftest import CORNELL_BOX

runner = CliRunner()


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    """Two points on the reference with the default measure settings (no warm-up)."""
    root = tmp_path_factory.mktemp("trust")
    scenario = root / "s.yaml"
    scenario.write_text(textwrap.dedent(f"""\
        name: s
        scene: {CORNELL_BOX}
        axes: {{bins: [16], a_min: [1/4], method: [ar, iv], backend: [reference]}}
        measure: {{warmup: 0}}
        """))
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv(reference_cache.CACHE_VARIABLE, "off")
        result = runner.invoke(app, ["run", str(scenario), "--out", str(root / "run")])
    assert result.exit_code == 0, result.output
    return root / "run"


def _copy(run_dir, target, change=None, manifest=None):
    shutil.copytree(run_dir, target)
    for path in (target / "points").glob("*.json"):
        document = json.loads(path.read_text())
        if change:
            change(document)
        path.write_text(json.dumps(document))
    if manifest:
        document = json.loads((target / "manifest.json").read_text())
        manifest(document)
        (target / "manifest.json").write_text(json.dumps(document))
    return target


def _times(factor):
    def change(document):
        for row in document["rows"]:
            if row["phase"] == "measure":
                row["ms"] *= factor(row)
    return change


def _compare(*args):
    return runner.invoke(app, ["compare", *map(str, args)])


def _steady(rng):
    """Replaces every measured time by 1 ms x 2 % noise (seeded): a run whose times do not
    depend on the machine this test runs on."""
    def change(document):
        for row in document["rows"]:
            if row["phase"] == "measure":
                row["ms"] = float(rng.lognormal(0, 0.02))
    return change


def test_a_run_with_noise_of_its_own_is_the_same_and_a_slowdown_fails(run_dir, tmp_path):
    rng = np.random.default_rng(7)
    run_dir = _copy(run_dir, tmp_path / "steady", _steady(rng))
    # another run of the same code: every time off by a few per cent, independently
    again = _copy(run_dir, tmp_path / "again", _times(lambda row: rng.lognormal(0, 0.03)))
    result = _compare(run_dir, again)
    assert result.exit_code == 0, result.output
    assert "0 slower" in result.output
    slower = _copy(run_dir, tmp_path / "slower", _times(lambda row: 1.5))
    result = _compare(run_dir, slower)
    assert result.exit_code == 1, result.output
    assert "REGRESSION" in result.output and "| link_creation |" in result.output
    frame = compare_runs(load(run_dir), load(slower)).frame
    totals = frame[frame["stage"] == "link_creation"]
    assert len(totals) == 2 and (totals["verdict"] == "slower").all()
    faster = _compare(slower, run_dir)
    assert faster.exit_code == 0 and "0 slower" in faster.output and "faster |" in faster.output


def test_links_per_second_is_compared_too(run_dir, tmp_path):
    run_dir = _copy(run_dir, tmp_path / "steady", _steady(np.random.default_rng(3)))
    slower = _copy(run_dir, tmp_path / "slower", _times(lambda row: 1.5))
    result = _compare(run_dir, slower, "--metric", "links_per_s", "--stage", "link_creation")
    assert result.exit_code == 1, result.output
    assert "A links_per_s" in result.output and "slower" in result.output
    bad = _compare(run_dir, slower, "--metric", "GBps")  # the reference reports no bytes
    assert isinstance(bad.exception, ResultsError) and "GBps" in str(bad.exception)
    typo = _compare(run_dir, slower, "--metric", "fps")
    assert isinstance(typo.exception, ConfigError) and typo.exception.key == "--metric"


def test_too_few_repetitions_are_undecided_and_say_how_many_would_do(run_dir, tmp_path):
    def keep_two(document):
        document["rows"] = [r for r in document["rows"]
                            if r["phase"] != "measure" or r["repetition"] < 2]
    few = _copy(run_dir, tmp_path / "few", keep_two)
    slower = _copy(few, tmp_path / "few-slower", _times(lambda row: 1.5))
    result = _compare(few, slower)
    assert result.exit_code == 0, result.output
    assert "0 slower" in result.output and "too few repetitions (2 and 2); 4 each would do" \
        in result.output


def test_a_stage_typo_is_an_error_listing_the_stages(run_dir):
    result = _compare(run_dir, run_dir, "--stage", "link_creaton")
    assert isinstance(result.exception, ConfigError) and result.exception.key == "--stage"
    assert "link_creation" in str(result.exception) and "oracle" in str(result.exception)


@pytest.mark.parametrize("change, message", [
    (lambda d: d.update(rows=[r for r in d["rows"] if r["phase"] != "measure"]),
     "no measured timing rows"),
    (lambda d: d["rows"][-1].update(ms=float("inf")), "expected a finite time > 0"),
])
def test_a_candidate_without_usable_times_is_an_error(run_dir, tmp_path, change, message):
    bad = _copy(run_dir, tmp_path / "bad", change)
    result = _compare(run_dir, bad)
    assert isinstance(result.exception, ResultsError), result.output
    assert message in str(result.exception) and str(bad) in str(result.exception)


def test_different_cards_clocks_or_settings_are_named_and_strict_refuses(run_dir, tmp_path):
    def other_card(manifest):
        manifest["environment"]["cpu"] = "Another CPU"
        manifest["resolved"]["measure"]["cache"] = "cold"
        manifest["environment"]["commit"] = "abc123"
    other = _copy(run_dir, tmp_path / "other", _times(lambda row: 1.0), other_card)
    result = _compare(run_dir, other)
    assert result.exit_code == 0, result.output
    assert "warning: the runs differ" in result.output
    assert "card of reference:cpu" in result.output and "Another CPU" in result.output
    assert "measure settings" in result.output and "B: commit abc123" in result.output
    strict = _compare(run_dir, other, "--strict")
    assert strict.exit_code == 2 and "refused" in strict.output

    def other_clock(document):
        for row in document["rows"]:
            row["timing"] = "cuda_event"
    clock = _copy(run_dir, tmp_path / "clock", other_clock)
    assert "timing method of reference:cpu" in _compare(run_dir, clock).output


def test_kernel_switches_are_recorded_shown_and_compared(run_dir, tmp_path, monkeypatch):
    from framework.core.switches import Switch, switches_set
    from framework.harness.measure.environment import environment
    from framework.report.load import load as load_results
    switch = Switch("LINKBENCH_TEST_FORM", ("a", "b"), {"*": "a"})
    monkeypatch.setenv(switch.variable, "b")
    assert environment()["switches"] == {"LINKBENCH_TEST_FORM": "b"} == switches_set()

    def switched(manifest):
        manifest["environment"]["switches"] = {switch.variable: "b"}
    other = _copy(run_dir, tmp_path / "switched", _times(lambda row: 1.0), switched)
    header = load_results(other).meta["switches"]
    assert header == "LINKBENCH_TEST_FORM=b"
    assert load_results(run_dir).meta["switches"] == "-"
    result = _compare(run_dir, other)
    assert "switches: none in A, {'LINKBENCH_TEST_FORM': 'b'} in B" in result.output, result.output


def test_too_few_repetitions_are_said_in_one_line_under_the_counts(run_dir, tmp_path):
    def keep_three(document):
        document["rows"] = [r for r in document["rows"]
                            if r["phase"] != "measure" or r["repetition"] < 3]
    few = _copy(run_dir, tmp_path / "few", keep_three)
    slower = _copy(few, tmp_path / "few-slower", _times(lambda row: 1.5))
    lines = _compare(few, slower).output.splitlines()
    counts = next(i for i, line in enumerate(lines) if line.startswith("0 slower"))
    line = lines[counts + 1]
    assert "keys undecided: too few repetitions to decide (as few as 3 in A and 3 in B" in line
    assert line.endswith("measure both runs with measure.repeats 4 or more"), line
    enough = _compare(run_dir, _copy(run_dir, tmp_path / "slower", _times(lambda row: 1.5)))
    assert "too few repetitions" not in enough.output
