"""A sweep says what failed: point names are unique, and the exit status is 0 (every point ok),
1 (a point ended in error or mismatch; the tables are still written) or 2 (bad input), as CI
reads it from ``linkbench run``.
"""

from __future__ import annotations

import sys

import pandas as pd
import pytest

from framework.cli.app import main
from framework.cli.commands.run import failed_points
from tests.test_output_paths import PAIR


def _scenario(tmp_path, a_min: str = "[1/4]", methods: str = "[ar, iv]"):
    scene = tmp_path / "pair.yaml"
    scene.write_text(PAIR)
    path = tmp_path / "sweep.yaml"
    path.write_text(f"name: sweep\nscene: {scene}\naxes: {{bins: [16], a_min: {a_min}, "
                    f"method: {methods}, backend: [reference]}}\n"
                    "measure: {modes: [staged], warmup: 0, repeats: 1}\n")
    return path


def _linkbench(monkeypatch, *args: str) -> int:
    """``linkbench ARGS`` through the entry point (``framework.cli.app.main``): its exit status."""
    monkeypatch.setattr(sys, "argv", ["linkbench", *args])
    with pytest.raises(SystemExit) as info:
        main()
    return info.value.code or 0


def test_a_min_values_with_one_point_name_are_refused_up_front(tmp_path, monkeypatch, capsys):
    path = _scenario(tmp_path, "[0.00012345671, 0.00012345672]", "[ar]")
    assert _linkbench(monkeypatch, "run", str(path), "--out", str(tmp_path / "run")) == 2
    error = capsys.readouterr().err.strip()
    assert len(error.splitlines()) == 1 and str(path) in error and "axes.a_min" in error
    assert "0.00012345671" in error and "0.00012345672" in error
    assert not (tmp_path / "run").exists()


def test_a_sweep_of_good_points_exits_0(tmp_path, monkeypatch):
    assert _linkbench(monkeypatch, "run", str(_scenario(tmp_path)), "--out",
                      str(tmp_path / "run")) == 0


def test_failed_points_exit_1_with_a_summary_and_the_tables(tmp_path, monkeypatch, capsys):
    import framework.harness.sweep.runner as runner_module

    measure = runner_module.measure_point

    def fail_iv(backend, geometry, *args, **kwargs):
        if geometry.config.method == "iv":
            raise RuntimeError("the iv point broke")
        return measure(backend, geometry, *args, **kwargs)

    monkeypatch.setattr(runner_module, "measure_point", fail_iv)
    out = tmp_path / "run"
    assert _linkbench(monkeypatch, "run", str(_scenario(tmp_path)), "--out", str(out)) == 1
    line = capsys.readouterr().err.strip().splitlines()[-1]
    assert line == "1 of 2 points failed: reference:cpu iv-n16-a1_4-p0 (error)"
    summary = pd.read_csv(out / "summary.csv")
    assert sorted(summary["status"]) == ["error", "ok"]
    assert (out / "results.csv").exists() and (out / "results.json").exists()


def test_the_failure_line_counts_mismatches_and_stays_short():
    rows = [{"backend": "warp", "device": "cpu", "point": f"ar-n16-a1_{k}-p0",
             "status": "mismatch" if k % 2 else "ok"} for k in range(20)]
    line = failed_points(pd.DataFrame(rows))
    assert line.startswith("10 of 20 points failed: warp:cpu ar-n16-a1_1-p0 (mismatch)")
    assert line.endswith("and 5 more") and "\n" not in line
    assert failed_points(pd.DataFrame(rows[:1])) is None
