"""Where outputs go: scenario names as path components, output files and directories checked
before any work, ``--force`` replacing regular files only, and outputs distinct from one another.

Every case here used to write outside the output directory, replace a special file or another
output of the same command, or compute everything before dying with a traceback.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
from typer.testing import CliRunner

from framework.cli.app import app
from framework.core.atomic import (OutputExistsError, check_output_directory, check_output_file,
                                   write_file)
from framework.core.errors import ConfigError
from framework.dynamic.movie import MIN_GIF_FPS
from framework.harness.results.directory import MAX_NAME, safe_name

runner = CliRunner()
# Two faces that see each other and one behind both (no links): links in milliseconds.
PAIR = textwrap.dedent("""\
    faces:
    - {name: floor, origin: [0, 0, 0], u: [0, 0, 1], v: [1, 0, 0], albedo: [0.5, 0.5, 0.5]}
    - {name: left, origin: [0, 0, 0], u: [0, 1, 0], v: [0, 0, 1], albedo: [0.5, 0.5, 0.5]}
    - {name: away, origin: [-2, -1, 0], u: [1, 0, 0], v: [0, 0, 1], albedo: [0.5, 0.5, 0.5]}
    lights:
    - {name: lamp, origin: [0.4, 0.99, 0.4], u: [0.2, 0, 0], v: [0, 0, 0.2], radiance: [9, 9, 9]}
    camera: {position: [0.5, 0.5, 2.0], look_at: [0.5, 0.5, 0.0], width: 16, height: 16}
    """)
LIGHT_ARGS = ["--bins", "16", "--amin", "1/4", "--bounces", "1"]


class WorkReached(Exception):
    """Raised in place of the command's work: every output check passed."""


def _reached(*args, **kwargs):
    raise WorkReached


def _one_line(error: BaseException) -> str:
    text = str(error)
    assert "\n" not in text and len(text) < 400, text
    return text


@pytest.fixture
def scene(tmp_path) -> Path:
    path = tmp_path / "pair.yaml"
    path.write_text(PAIR)
    return path


def _scenario(tmp_path: Path, scene: Path, name: str, extra: str = "") -> Path:
    path = tmp_path / "scenario.yaml"
    path.write_text(f"name: {json.dumps(name)}\nscene: {scene}\n"
                    "axes: {bins: [16], a_min: [1/4], method: [ar], backend: [reference]}\n"
                    "measure: {modes: [staged], warmup: 0, repeats: 1}\n" + extra)
    return path


def _animated(tmp_path: Path, scene: Path, name: str, fps: float = 12) -> Path:
    path = tmp_path / "animated.yaml"
    path.write_text(textwrap.dedent(f"""\
        name: {json.dumps(name)}
        scene: {scene}
        config: {{bins: 16, a_min: 1/4, method: ar, push_down: 0}}
        bounces: 1
        render: {{width: 16, height: 16}}
        animation:
          duration: 1.0
          frames: 2
          playback_fps: {fps}
          groups:
          - name: lamp
            lights: [lamp]
            path: {{type: orbit, centre: [0.5, 0.99, 0.5], radius: 0.1, axis: [0, 1, 0], period: 1.0}}
        """))
    return path


def _tree(root: Path) -> list[str]:
    return sorted(str(p.relative_to(root)) for p in root.rglob("*"))


# ----- 1. scenario names become one safe path component inside the output root ------------
@pytest.mark.parametrize("name, slug", [("/tmp/escaped", "_tmp_escaped"), ("../x", "_x"),
                                        ("a/b/c", "a_b_c"), ("..", "run"), (".hidden", "hidden"),
                                        ("-rf", "rf"), ("é ß\x00", "____"),
                                        ("table1-v2.0_x", "table1-v2.0_x")])
def test_safe_name(name, slug):
    assert safe_name(name) == slug
    assert len(safe_name("x" * 300)) == MAX_NAME


@pytest.mark.parametrize("kind", ["absolute", "../x", "a/b/c"])
def test_run_name_stays_inside_results(tmp_path, scene, monkeypatch, kind):
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    name = {"absolute": str(tmp_path / "escaped"), "../x": "../x", "a/b/c": "a/b/c"}[kind]
    result = runner.invoke(app, ["run", str(_scenario(tmp_path, scene, name))])
    assert result.exit_code == 0, result.output
    runs = list((work / "results").iterdir())
    assert len(runs) == 1 and runs[0].name.startswith(safe_name(name) + "-")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["pair.yaml", "scenario.yaml", "work"]
    manifest = json.loads((runs[0] / "manifest.json").read_text())
    assert manifest["scenario"]["name"] == name  # the name itself is kept as written
    assert manifest["run_id"] == runs[0].name


def test_animated_name_stays_one_component_of_the_run_id(tmp_path, scene, monkeypatch):
    work = tmp_path / "a" / "b" / "c"
    work.mkdir(parents=True)
    monkeypatch.chdir(work)
    path = _animated(tmp_path, scene, "../../../x")
    results = work / "frames"
    result = runner.invoke(app, ["animate", str(path), "--out", str(work / "a.gif"),
                                 "--warmup", "0", "--results", str(results)])
    assert result.exit_code == 0, result.output
    assert sorted(p.name for p in work.iterdir()) == ["a.gif", "frames"]
    assert sorted(p.name for p in results.iterdir()) == ["frames.csv", "frames.json",
                                                         "stages.csv"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a", "animated.yaml", "pair.yaml"]
    from framework.cli.commands.animate import run_id
    from framework.harness.sweep.animation_file import load_animated_scenario
    name = run_id(load_animated_scenario(path), "reference", "cpu")
    assert name.startswith("_.._.._x-reference-cpu-") and "/" not in name


# ----- 2. --force replaces regular files only; outputs are distinct -------------------------
def test_special_files_are_never_replaced(tmp_path):
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    for force in (False, True):
        with pytest.raises(ConfigError, match="a FIFO"):
            check_output_file(fifo, "--out", force)
    with pytest.raises(ConfigError, match="character device"):
        check_output_file("/dev/null", "--out", force=True)  # checked only, never written
    with pytest.raises(OutputExistsError, match="not a regular file"):
        write_file(fifo, lambda stream: stream.write(b"x"))
    assert fifo.is_fifo()


def test_render_force_refuses_a_fifo_before_any_work(tmp_path, scene, monkeypatch):
    monkeypatch.setattr("framework.cli.options.run_light", _reached)
    fifo = tmp_path / "out.png"
    os.mkfifo(fifo)
    result = runner.invoke(app, ["render", str(scene), *LIGHT_ARGS, "--out", str(fifo), "--force"])
    assert isinstance(result.exception, ConfigError), result.output
    assert "--out" in _one_line(result.exception) and fifo.is_fifo()


@pytest.mark.parametrize("command", ["render", "figure7"])
@pytest.mark.parametrize("force", [False, True])
def test_two_outputs_at_one_path_are_refused(tmp_path, scene, monkeypatch, command, force):
    monkeypatch.setattr("framework.cli.options.run_light", _reached)
    monkeypatch.setattr("framework.dynamic.figure7.measure_panel", _reached)
    monkeypatch.chdir(tmp_path)
    second = "--raw" if command == "render" else "--report"
    args = [command, *(["--scene"] if command == "figure7" else []), str(scene),
            "--out", "x.png", second, "./x.png", *(["--force"] if force else [])]
    result = runner.invoke(app, args)
    assert isinstance(result.exception, ConfigError), result.output
    assert f"--out and {second}" in _one_line(result.exception)
    assert not (tmp_path / "x.png").exists()


def test_animate_out_and_results_at_one_path_are_refused(tmp_path, scene, monkeypatch):
    monkeypatch.setattr("framework.cli.commands.animate.prepare_ms", _reached)
    path = _animated(tmp_path, scene, "x")
    result = runner.invoke(app, ["animate", str(path), "--out", str(tmp_path / "a.gif"),
                                 "--results", str(tmp_path / "a.gif")])
    assert isinstance(result.exception, ConfigError), result.output
    assert "--out and --results" in _one_line(result.exception)


# ----- 10. every output path checked before the work ----------------------------------------
def _bad_file_paths(tmp_path: Path) -> dict[str, Path]:
    (tmp_path / "dir").mkdir()
    (tmp_path / "file").write_text("x")
    paths = {"directory": tmp_path / "dir", "below a file": tmp_path / "file" / "x.png"}
    if Path("/proc/self").is_dir():
        paths["/proc"] = Path("/proc/linkbench-x.png")
    return paths


@pytest.mark.parametrize("case", ["directory", "below a file", "/proc"])
def test_render_out_is_checked_before_the_work(tmp_path, scene, monkeypatch, case):
    paths = _bad_file_paths(tmp_path)
    if case not in paths:
        pytest.skip("no /proc on this system")
    monkeypatch.setattr("framework.cli.options.run_light", _reached)
    for force in ([], ["--force"]):
        result = runner.invoke(app, ["render", str(scene), *LIGHT_ARGS, "--out",
                                     str(paths[case]), *force])
        assert isinstance(result.exception, ConfigError), result.output
        assert "--out" in _one_line(result.exception)


def test_output_directories_must_be_directories(tmp_path):
    (tmp_path / "file").write_text("x")
    for path in (tmp_path / "file", tmp_path / "file" / "run"):
        with pytest.raises(ConfigError, match="--out"):
            check_output_directory(path, "--out")
    assert check_output_directory(tmp_path / "new" / "run", "--out") == tmp_path / "new" / "run"
    assert not (tmp_path / "new").exists()  # checked, not created


def test_run_out_file_is_refused_before_the_work(tmp_path, scene, monkeypatch):
    monkeypatch.setattr("framework.harness.sweep.runner.measure_point", _reached)
    (tmp_path / "file").write_text("x")
    result = runner.invoke(app, ["run", str(_scenario(tmp_path, scene, "x")), "--out",
                                 str(tmp_path / "file")])
    assert isinstance(result.exception, ConfigError), result.output
    assert "--out" in _one_line(result.exception)


@pytest.mark.parametrize("option", ["--results", "--out"])
def test_animate_outputs_are_checked_before_the_frames(tmp_path, scene, monkeypatch, option):
    monkeypatch.setattr("framework.cli.commands.animate.prepare_ms", _reached)
    (tmp_path / "file.gif").write_text("x")
    (tmp_path / "dir.gif").mkdir()
    bad = {"--results": ["--out", str(tmp_path / "a.gif"), "--results", str(tmp_path / "file.gif")],
           "--out": ["--out", str(tmp_path / "dir.gif"), "--force"]}[option]
    result = runner.invoke(app, ["animate", str(_animated(tmp_path, scene, "x")), *bad])
    assert isinstance(result.exception, ConfigError), result.output
    assert option in _one_line(result.exception)


def test_gif_playback_rate_is_checked_before_the_frames(tmp_path, scene, monkeypatch):
    monkeypatch.setattr("framework.cli.commands.animate.prepare_ms", _reached)
    path = _animated(tmp_path, scene, "x", fps=0.001)
    args = ["animate", str(path), "--out", str(tmp_path / "a.gif"), "--results",
            str(tmp_path / "r")]
    result = runner.invoke(app, args)
    assert isinstance(result.exception, ConfigError), result.output
    text = _one_line(result.exception)
    assert str(path) in text and "animation.playback_fps" in text and "0.001" in text
    assert sorted(p.name for p in tmp_path.iterdir()) == ["animated.yaml", "pair.yaml"]
    # The slowest rate a GIF holds passes the check (and reaches the frames).
    path = _animated(tmp_path, scene, "x", fps=MIN_GIF_FPS * 1.001)
    assert isinstance(runner.invoke(app, args).exception, WorkReached)


def test_report_outputs_are_checked_before_loading(tmp_path):
    (tmp_path / "file").write_text("x")
    result = runner.invoke(app, ["report", str(tmp_path / "missing"), "--site",
                                 str(tmp_path / "file")])
    assert isinstance(result.exception, ConfigError) and "--site" in str(result.exception)
    result = runner.invoke(app, ["report", str(tmp_path / "missing"), "--out", str(tmp_path)])
    assert isinstance(result.exception, ConfigError) and "--out" in str(result.exception)


def test_linkbench_exits_2_with_one_line_on_a_bad_output(tmp_path, scene):
    """The installed command line: a directory as --out is bad input (status 2), one line on
    stderr, and nothing computed."""
    done = subprocess.run([sys.executable, "-m", "framework", "render", str(scene), *LIGHT_ARGS,
                           "--out", str(tmp_path)], capture_output=True, text=True, check=False)
    assert done.returncode == 2, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: command line: --out"), done.stderr
    assert "NP=" not in done.stdout
