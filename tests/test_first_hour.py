"""A new user's first hour: shipped scenarios by name from any directory, ``--version``, clear
errors for the usual mix-ups, a summary that fits 80 columns, one ``backend:device`` label and
no GPU-driver warning where no GPU is expected."""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
import textwrap

import pytest
from typer.testing import CliRunner

from framework.cli.app import app, package_version
from framework.cli.console import target_label
from framework.harness.sweep.scenario import load_scenario, resolve, shipped_scenarios
from tests.conftest import CORNELL_BOX, ROOT

runner = CliRunner()


def test_shipped_scenarios_load_by_name_from_another_directory(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    loaded = load_scenario("smoke")
    assert loaded.name == "smoke" and loaded.points
    assert resolve("table1.yaml") == shipped_scenarios()["table1"]
    assert resolve("cornell_box", scenes=True).name == "cornell_box.yaml"


def test_an_existing_file_wins_over_a_shipped_name(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "smoke.yaml").write_text("name: mine\n")
    assert resolve("smoke.yaml") == tmp_path.joinpath("smoke.yaml").relative_to(tmp_path)


def test_an_unknown_name_lists_the_shipped_ones(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    result = runner.invoke(app, ["run", "smokee"])
    assert result.exit_code != 0
    assert "smokee" in str(result.exception) and "table1" in str(result.exception)


def test_the_repository_path_still_names_the_shipped_file():
    assert (ROOT / "scenarios" / "smoke.yaml").resolve() == shipped_scenarios()["smoke"].resolve()


def test_scenarios_lists_names_descriptions_and_times():
    result = runner.invoke(app, ["scenarios"], env={"COLUMNS": "200"})
    assert result.exit_code == 0, result.output
    for name in ("default", "smoke", "table1"):
        assert name in result.output
    assert " s " in result.output or " min " in result.output


def test_version_answers():
    result = runner.invoke(app, ["--version"])
    assert result.exit_code == 0
    assert result.output.strip() == f"linkbench {package_version()}"


def test_resume_requires_out():
    result = runner.invoke(app, ["run", "smoke", "--resume"])
    assert result.exit_code != 0
    assert "--resume" in str(result.exception) and "--out" in str(result.exception)


def test_a_scene_passed_to_run_is_named_a_scene():
    result = runner.invoke(app, ["run", str(CORNELL_BOX)])
    assert result.exit_code != 0
    assert "this file is a scene" in str(result.exception)


def test_the_summary_fits_80_columns_without_ellipsis(tmp_path):
    scenario = tmp_path / "tiny.yaml"
    scenario.write_text(textwrap.dedent(f"""\
        name: tiny
        scene: {CORNELL_BOX}
        axes: {{bins: [16], a_min: [1/4, 1/1024], method: [ar, iv], backend: [reference]}}
        measure: {{modes: [staged], warmup: 0, repeats: 1}}
        """))
    result = runner.invoke(app, ["run", str(scenario), "--out", str(tmp_path / "run")],
                           env={"COLUMNS": "80"})
    assert result.exit_code == 0, result.output
    assert "Table 1, AR" in result.output and "Table 1, IV" in result.output
    assert "…" not in result.output
    assert max(len(line) for line in result.output.splitlines()) <= 80
    assert "reference:cpu" in result.output


@pytest.mark.parametrize("backend, device, label", [
    ("warp", "cuda:0", "warp:cuda:0"), ("reference", "cpu", "reference:cpu"),
    ("opencl", "opencl:pocl", "opencl:pocl"), ("torch", "cpu", "torch:cpu")])
def test_one_label_format(backend, device, label):
    assert target_label(backend, device) == label


def test_no_cuda_driver_warning_without_a_driver():
    pytest.importorskip("warp", reason="warp-lang is not installed")
    from backends.warp.device import cuda_driver_present
    if cuda_driver_present():
        pytest.skip("a CUDA driver is present: Warp's warning would not be printed anyway")
    done = subprocess.run([sys.executable, "-c", "from backends.warp.device import devices; "
                           "print([d.name for d in devices()])"],
                          capture_output=True, text=True, cwd=ROOT, check=True)
    assert "cpu" in done.stdout
    assert "CUDA driver" not in done.stderr, done.stderr


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    """A report site of a tiny reference run (2 points)."""
    pytest.importorskip("plotly", reason="plotly is not installed (the report extra)")
    root = tmp_path_factory.mktemp("site")
    scenario = root / "tiny.yaml"
    scenario.write_text(textwrap.dedent(f"""\
        name: tiny
        scene: {CORNELL_BOX}
        axes: {{bins: [64], a_min: [1/16], method: [ar, iv], backend: [reference]}}
        measure: {{modes: [staged], warmup: 0, repeats: 2, bounces: 1}}
        """))
    assert runner.invoke(app, ["run", str(scenario), "--out", str(root / "run")]).exit_code == 0
    result = runner.invoke(app, ["report", str(root / "run"), "--site", str(root / "site")])
    assert result.exit_code == 0, result.output
    return root / "site"


def test_the_site_opens_with_self_contained_interactive_charts(site):
    page = (site / "index.html").read_text()
    assert page.index("plotly") < page.index("<table")
    assert re.search(r"<script[^>]*\ssrc=[\"']?https?:", page) is None  # plotly.js inline
    assert "GTX 260 (paper)" in page and "reference:cpu" in page


def test_the_site_renders_in_a_headless_browser(site, tmp_path):
    browser = next((shutil.which(n) for n in ("chromium", "chromium-browser") if shutil.which(n)),
                   None)
    if browser is None:
        pytest.skip("no chromium installed (Debian's chromium package) for the screenshot")
    shot = tmp_path / "index.png"
    done = subprocess.run([browser, "--headless", "--no-sandbox", "--disable-gpu",
                           "--enable-logging=stderr", "--v=0", f"--screenshot={shot}",
                           "--window-size=1200,900", (site / "index.html").as_uri()],
                          capture_output=True, text=True, timeout=120)
    assert shot.stat().st_size > 10_000, done.stderr
    errors = [line for line in done.stderr.splitlines()
              if "CONSOLE" in line and ("Error" in line or "ERROR" in line)]
    assert errors == []


def test_a_scenario_names_a_shipped_scene_and_a_missing_file_is_said_once(tmp_path):
    from framework.core.errors import ConfigError
    from framework.harness.sweep.scenario import load_scenario
    scenario = tmp_path / "s.yaml"
    scenario.write_text("scene: cornell_box\naxes: {bins: [16], a_min: [1/4], method: [ar]}\n")
    assert load_scenario(scenario).scene.faces  # the shipped canonical box
    scenario.write_text("scene: no_such_scene\naxes: {bins: [16], a_min: [1/4], method: [ar]}\n")
    with pytest.raises(ConfigError) as info:
        load_scenario(scenario)
    assert str(info.value).count("got") == 1 and "missing" in str(info.value)


def test_backends_says_in_one_short_line_why_a_gpu_is_absent():
    from typer.testing import CliRunner

    from framework.cli.app import app
    from framework.harness.measure.environment import backend_inventory
    inventory = backend_inventory()
    reasons = [r for info in inventory.values() if info["available"] for r in info["absent"]]
    for name, info in inventory.items():
        gpu = any(d["kind"] == "gpu" for d in info.get("devices", []))
        assert not (gpu and info.get("absent")), f"{name} lists a GPU and says one is absent"
    for reason in reasons:
        assert "\n" not in reason and len(reason) <= 60, reason
    if not reasons:
        pytest.skip("every GPU-capable backend found its GPU here")
    output = CliRunner().invoke(app, ["backends"], env={"COLUMNS": "200"}).output
    assert all(reason in output for reason in reasons), output
