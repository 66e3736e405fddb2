"""The command line end to end on the reference backend (small configurations)."""

from __future__ import annotations

import textwrap

import numpy as np
import pandas as pd
from typer.testing import CliRunner

from framework.cli.app import app
from tests.conftest import CORNELL_BOX

runner = CliRunner()


def _scenario(tmp_path):
    path = tmp_path / "tiny.yaml"
    path.write_text(textwrap.dedent(f"""\
        name: tiny
        scene: {CORNELL_BOX}
        axes: {{bins: [16], a_min: [1/4, 1/16], method: [ar, iv], backend: [reference]}}
        measure: {{modes: [staged, fast], warmup: 0, repeats: 2}}
        """))
    return path


def test_backends_lists_the_reference():
    result = runner.invoke(app, ["backends"])
    assert result.exit_code == 0, result.output
    assert "reference" in result.output


def test_run_writes_tidy_tables_and_resumes(tmp_path):
    out = tmp_path / "run"
    result = runner.invoke(app, ["run", str(_scenario(tmp_path)), "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert "Table 1" in result.output
    rows = pd.read_csv(out / "results.csv")
    summary = pd.read_csv(out / "summary.csv")
    assert len(summary) == 4 and (summary["status"] == "ok").all()
    measured = rows[rows["phase"] == "measure"]
    assert set(measured["mode"]) == {"staged", "fast"}
    assert {"oracle", "scan", "refine", "link_creation"} <= set(measured["stage"])
    assert set(measured.groupby(["point", "mode", "stage"])["repetition"].nunique()) == {2}
    # A second run into the same directory needs --resume and redoes nothing.
    again = runner.invoke(app, ["run", str(_scenario(tmp_path)), "--out", str(out)])
    assert again.exit_code != 0
    (out / "points" / sorted(p.name for p in (out / "points").iterdir())[0]).unlink()
    resumed = runner.invoke(app, ["run", str(_scenario(tmp_path)), "--out", str(out), "--resume"])
    assert resumed.exit_code == 0, resumed.output
    assert "3 of 4 points done" in resumed.output
    assert len(pd.read_csv(out / "summary.csv")) == 4


def test_links_exports_documented_arrays(tmp_path):
    out = tmp_path / "links.npz"
    args = ["links", str(CORNELL_BOX), "--bins", "64", "--amin", "1/16", "--method", "iv",
            "--out", str(out)]
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    data = np.load(out)
    assert int(data["NP"]) == 560 and int(data["NL"]) == 7526
    assert data["tree_key"].shape == (560,) and data["recoded_dst"].shape == (7526,)
    assert len(np.unique(data["recoded_dst"])) == 7526
    assert runner.invoke(app, args).exit_code != 0  # never overwritten without --force


def test_bad_amin_on_the_command_line_is_a_clear_error(tmp_path):
    result = runner.invoke(app, ["links", str(CORNELL_BOX), "--bins", "64", "--amin", "1/0",
                                 "--out", str(tmp_path / "x.npz")])
    assert result.exit_code != 0
    assert "--amin" in str(result.exception)


def test_run_with_no_matching_device_is_a_clear_error(tmp_path):
    out = tmp_path / "run"
    result = runner.invoke(app, ["run", str(_scenario(tmp_path)), "--device", "nosuchkind",
                                 "--backend", "reference", "--out", str(out)])
    assert result.exit_code != 0
    assert "nosuchkind" in str(result.exception)
    assert not out.exists()
