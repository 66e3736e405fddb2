"""A scenario over several scenes (``scenes:``), and the report's growth section from a small
run of it (no timing assertions)."""

from __future__ import annotations

import math
import textwrap

import pytest
from typer.testing import CliRunner

from framework.cli.app import app
from framework.core.errors import ConfigError
from framework.harness.sweep.scenario import load_scenario
from framework.report import build_table, format_table, load
from framework.report.growth import exponent, growth_points

runner = CliRunner()


def test_shipped_growth_scenarios_load_and_expand():
    pytest.importorskip("tinyobjloader", reason="tinyobjloader (a core dependency) is not installed")
    small = load_scenario("growth_cpu")
    assert [len(s.faces) for s in small.scenes.values()] == [16, 32, 64, 128, 256, 512, 975]
    assert [p.scene for p in small.points] == list(small.scenes)
    assert small.points[1].key == "random32-s1-ar-n16-a1_4-p0"
    big = load_scenario("growth")
    assert max(len(s.faces) for s in big.scenes.values()) == 10_000
    assert "building_floor" in big.scenes and len(big.points) == 2 * len(big.scenes)


@pytest.mark.parametrize("scenes, fragment", [
    ("[cornell_box, cornell_box]", "scenes of distinct names"),
    ("[{random: 1}]", "an integer from 2 to 100000"),
    ("[{random: 8, colour: 1}]", "unknown key"),
    ("[]", "a list of 1 to 1000 scenes"),
    ("[7]", "a scene file, a shipped scene's name"),
])
def test_bad_scene_lists_name_the_entry(tmp_path, scenes, fragment):
    path = tmp_path / "s.yaml"
    path.write_text(f"scenes: {scenes}\naxes: {{bins: [16], a_min: [1/4], method: [ar]}}\n")
    with pytest.raises(ConfigError, match="scenes") as info:
        load_scenario(path)
    assert fragment in str(info.value)


def test_scene_and_scenes_together_are_refused(tmp_path):
    path = tmp_path / "s.yaml"
    path.write_text("scene: cornell_box\nscenes: [cornell_box]\n"
                    "axes: {bins: [16], a_min: [1/4], method: [ar]}\n")
    with pytest.raises(ConfigError, match="one of them"):
        load_scenario(path)


def test_exponent_is_the_log_log_slope():
    assert exponent([10, 100, 1000], [3, 300, 30000]) == pytest.approx(2.0)
    assert math.isnan(exponent([10, 10], [1, 2]))
    assert math.isnan(exponent([10], [1]))


@pytest.fixture(scope="module")
def growth_run(tmp_path_factory):
    root = tmp_path_factory.mktemp("growth")
    scenario = root / "g.yaml"
    scenario.write_text(textwrap.dedent("""\
        name: g
        scenes: [cornell_box, {random: 24, seed: 2}, {random: 48, seed: 2}]
        axes: {bins: [16], a_min: [1/4], method: [ar], backend: [reference]}
        measure: {warmup: 0, repeats: 1, bounces: 0, check: false}
        """))
    out = root / "run"
    result = runner.invoke(app, ["run", str(scenario), "--out", str(out)])
    assert result.exit_code == 0, result.output
    return out


def test_a_run_over_scenes_records_each_scene_and_its_faces(growth_run):
    m = load(growth_run)
    assert sorted(m.summaries["faces"]) == [16, 24, 48]
    assert set(m.summaries["scene"]) == {"cornell_box", "random24-s2", "random48-s2"}
    assert not m.missing
    points = growth_points(m)
    assert (points["NL"] > 0).all() and points["LC ms"].notna().all()


def test_the_growth_table_and_chart_render(growth_run, tmp_path):
    m = load(growth_run)
    table = build_table(m, "growth")
    (block,) = table.blocks
    assert list(block.frame["scene"])[-3:] == ["exponent vs F", "exponent vs F, larger half",
                                               "exponent vs NL"]
    assert list(block.frame["F"])[:3] == ["16", "24", "48"]
    text = format_table(table, m, "md")
    assert "exponent vs F" in text and "reference" in text
    result = runner.invoke(app, ["report", str(growth_run), "--site", str(tmp_path / "site")])
    assert result.exit_code == 0, result.output
    assert (tmp_path / "site" / "growth.png").stat().st_size > 1000
    assert "Growth with the number of faces" in (tmp_path / "site" / "growth.md").read_text()
    assert "exponent vs F" in (tmp_path / "site" / "index.html").read_text()


def test_a_run_of_one_scene_has_no_growth_blocks(growth_run):
    m = load(growth_run)
    m.summaries = m.summaries[m.summaries["scene"] == "cornell_box"]
    assert len(build_table(m, "growth").blocks[0].frame) == 4  # one scene, three exponent rows
    m.summaries = m.summaries.drop(columns=["faces"])
    assert build_table(m, "growth").blocks == []
