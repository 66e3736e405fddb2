"""Fully dynamic scenes: keyframes, rigid motion, the animated scenario parser, and
``linkbench animate`` / ``linkbench figure7`` end to end on the reference (tiny configurations)."""

from __future__ import annotations

import dataclasses
import json
import math
import textwrap
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from PIL import Image
from typer.testing import CliRunner

from framework.cli.app import app
from framework.core.errors import ConfigError
from framework.dynamic.animation import KeyframeTrack, LinearPath, OrbitPath, SpinPath
from framework.dynamic.rigid import corners, rotation_matrix, rotation_vector
from framework.harness.sweep.animation_file import load_animated_scenario
from tests.conftest import CORNELL_BOX, ROOT

runner = CliRunner()
DYNAMIC = ROOT / "scenarios" / "dynamic.yaml"
UP = (0.0, 1.0, 0.0)


def _track(*frames):
    """KeyframeTrack from (t, translation, angle_deg about y) tuples."""
    return KeyframeTrack(np.array([f[0] for f in frames], dtype=float),
                         np.array([f[1] for f in frames], dtype=float),
                         np.stack([rotation_vector(UP, f[2]) for f in frames]))


def test_rotation_matrix_is_a_right_handed_rotation():
    r = rotation_matrix(rotation_vector(UP, 90.0))
    np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(r) == pytest.approx(1.0)
    np.testing.assert_allclose(r @ [1.0, 0.0, 0.0], [0.0, 0.0, -1.0], atol=1e-12)


def test_keyframes_interpolate_linearly_and_hold_outside():
    track = _track((1.0, (0, 0, 0), 0.0), (3.0, (0.2, 0, -0.4), 90.0))
    pivot = np.array([0.5, 0.0, 0.5])
    middle = track.pose(2.0, pivot)
    np.testing.assert_allclose(middle.translation, [0.1, 0.0, -0.2])
    np.testing.assert_allclose(middle.rotation, rotation_matrix(rotation_vector(UP, 45.0)))
    np.testing.assert_allclose(track.pose(0.0, pivot).translation, 0.0)
    np.testing.assert_allclose(track.pose(9.0, pivot).translation, [0.2, 0.0, -0.4])
    np.testing.assert_allclose(middle.point(tuple(pivot)), pivot + [0.1, 0.0, -0.2])


def test_keyframes_about_one_axis_keep_turning_past_half_a_turn():
    track = _track((0.0, (0, 0, 0), 0.0), (1.0, (0, 0, 0), 360.0))
    quarter = track.pose(0.75, np.zeros(3)).rotation
    np.testing.assert_allclose(quarter, rotation_matrix(rotation_vector(UP, 270.0)), atol=1e-12)


def test_paths():
    pivot = np.array([0.5, 0.9, 0.5])
    orbit = OrbitPath(np.array([0.5, 0.9, 0.5]), np.array(UP), 0.2, 4.0)
    for t in (0.0, 0.7, 2.0):
        pose = orbit.pose(t, pivot)
        moved = np.array(pose.point(tuple(pivot)))
        assert np.linalg.norm(moved - [0.5, 0.9, 0.5]) == pytest.approx(0.2)
        np.testing.assert_allclose(pose.rotation, np.eye(3))
    np.testing.assert_allclose(orbit.pose(1.0, pivot).point(tuple(pivot)), [0.5, 0.9, 0.3])
    line = LinearPath(np.zeros(3), np.array([0.0, 0.0, 0.4]), 2.0, pingpong=True)
    np.testing.assert_allclose(line.pose(1.0, pivot).translation, [0, 0, 0.2])
    np.testing.assert_allclose(line.pose(3.0, pivot).translation, [0, 0, 0.2])
    np.testing.assert_allclose(line.pose(4.0, pivot).translation, 0.0, atol=1e-12)
    spin = SpinPath(np.array(UP), 4.0)
    np.testing.assert_allclose(spin.pose(1.0, pivot).rotation,
                               rotation_matrix(rotation_vector(UP, 90.0)), atol=1e-12)


def _incidence(faces):
    """For every corner of every face, the set of (face, corner) pairs at the same point."""
    points = [(i, k, p) for i, f in enumerate(faces) for k, p in enumerate(corners(f))]
    return {(i, k): frozenset((j, m) for j, m, q in points if np.linalg.norm(p - q) < 1e-9)
            for i, k, p in points}


@pytest.mark.parametrize("t", [0.4, 1.1, 2.9])
def test_a_moving_block_keeps_its_areas_and_stays_closed(t):
    scenario = load_animated_scenario(DYNAMIC)
    group = scenario.animation.groups[0]
    rest = [scenario.scene.faces[i] for i in group.faces]
    moved = [scenario.animation.frame(t).faces[i] for i in group.faces]
    assert [f.name for f in moved] == [f.name for f in rest]
    for before, after in zip(rest, moved):
        assert np.linalg.norm(np.cross(after.u, after.v)) == pytest.approx(
            np.linalg.norm(np.cross(before.u, before.v)), rel=1e-12)
    assert _incidence(moved) == _incidence(rest)
    assert max(len(shared) for shared in _incidence(moved).values()) == 3
    assert min(c[1] for f in moved for c in corners(f)) == pytest.approx(0.0, abs=1e-12)
    others = [i for i in range(len(scenario.scene.faces)) if i not in group.faces]
    frame = scenario.animation.frame(t)
    assert all(frame.faces[i] == scenario.scene.faces[i] for i in others)


def test_the_light_orbits_and_keeps_facing_down():
    scenario = load_animated_scenario(DYNAMIC)
    rest = scenario.scene.lights[0]
    light = scenario.animation.frame(0.8).lights[0]
    np.testing.assert_allclose(np.cross(light.u, light.v), np.cross(rest.u, rest.v), atol=1e-12)
    centre = corners(light).mean(axis=0)
    assert math.hypot(centre[0] - 0.5, centre[2] - 0.5) == pytest.approx(0.15)


def test_times_cover_one_loop_without_repeating_the_first_frame():
    animation = load_animated_scenario(DYNAMIC).animation
    times = animation.times(4)
    np.testing.assert_allclose(times, [0.0, 0.75, 1.5, 2.25])
    with pytest.raises(ValueError, match="frames"):
        animation.times(0)


def _write(tmp_path, animation: str, extra: str = "") -> str:
    path = tmp_path / "anim.yaml"
    path.write_text(textwrap.dedent(f"""\
        name: tiny
        scene: {CORNELL_BOX}
        config: {{bins: 4, a_min: 1/4, method: ar}}
        bounces: 1
        render: {{width: 16, height: 12}}
        """) + extra + textwrap.dedent(animation))
    return str(path)


GOOD = """\
animation:
  frames: 2
  groups:
  - name: block
    faces: [tall_*]
    keyframes:
    - {t: 0, rotate: {axis: [0, 1, 0], angle_deg: 0}}
    - {t: 1, translate: [0, 0, 0.05], rotate: {axis: [0, 1, 0], angle_deg: 30}}
  - name: lamp
    lights: [ceiling_light]
    path: {type: linear, end: [0.05, 0, 0], duration: 1, pingpong: true}
"""


@pytest.mark.parametrize("animation, key, words", [
    (GOOD.replace("[tall_*]", "[tall_*, tall_roof]"), "groups[0](block).faces[1]", "tall_top"),
    (GOOD.replace("{t: 1,", "{t: 0,"), "keyframes[1].t", "increase"),
    (GOOD.replace("keyframes:", "spin: 1\n    keyframes:"), "animation.groups[0].spin", "unknown"),
    (GOOD.replace("[ceiling_light]", "[ceiling_light]\n    faces: [tall_top]"),
     "groups[1](lamp)", "already in group 'block'"),
    (GOOD.replace("type: linear", "type: helix"), "path.type", "orbit"),
    (GOOD.replace("axis: [0, 1, 0], angle_deg: 30", "axis: [0, 0, 0], angle_deg: 30"),
     "rotate.axis", "non-zero"),
    (GOOD.replace("    path: {type: linear, end: [0.05, 0, 0], duration: 1, pingpong: true}\n",
                  "    path: {type: spin, period: 2}\n    keyframes: [{t: 0}]\n"),
     "groups[1](lamp)", "exactly one of keyframes or path"),
])
def test_parser_errors_name_the_file_and_the_key(tmp_path, animation, key, words):
    path = _write(tmp_path, animation)
    with pytest.raises(ConfigError) as error:
        load_animated_scenario(path)
    assert error.value.source == path
    assert key in error.value.key
    assert words in str(error.value)


def test_parser_errors_on_config_and_unknown_keys(tmp_path):
    path = _write(tmp_path, GOOD.replace("frames: 2", "frames: 2\n  speed: 3"))
    with pytest.raises(ConfigError, match=r"animation\.speed"):
        load_animated_scenario(path)
    path = tmp_path / "bins.yaml"
    good = Path(_write(tmp_path, GOOD)).read_text()
    path.write_text(good.replace("bins: 4", "bins: 5"))
    with pytest.raises(ConfigError, match=r"config\.bins"):
        load_animated_scenario(path)


def test_animate_writes_a_gif_and_the_per_frame_table(tmp_path):
    scenario = _write(tmp_path, GOOD)
    out, results = tmp_path / "anim.gif", tmp_path / "results"
    args = ["animate", scenario, "--frames", "3", "--warmup", "0", "--out", str(out),
            "--results", str(results), "--size", "20x16"]
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    with Image.open(out) as gif:
        assert gif.n_frames == 3 and gif.size == (20, 16)
    frames = pd.read_csv(results / "frames.csv")
    assert sorted(frames["frame"].unique()) == [0, 1, 2]
    assert set(frames["phase"]) == {"scene", "lc", "direct", "it", "render", "device", "frame"}
    assert (frames["ms"] > 0).all() and (frames["NL"] > 0).all()
    stages = pd.read_csv(results / "stages.csv")
    assert {"oracle", "recode_links", "gather", "render"} <= set(stages["stage"])
    lc = stages[stages["phase"] == "lc"].groupby("frame")["ms"].sum()
    np.testing.assert_allclose(lc.to_numpy(), frames[frames["phase"] == "lc"]["ms"].to_numpy())
    document = json.loads((results / "frames.json").read_text())
    summary = document["summary"]
    assert summary["frames"] == 3
    assert document["manifest"]["frame_steps"][:3] == ["pose", "upload", "link_creation"]
    assert document["manifest"]["frames_run_again"] == 0
    assert 0 < summary["fps_worst"] <= summary["fps_median"]
    assert "fps: median" in result.output
    again = runner.invoke(app, args[:-4] + ["--results", str(results), "--force"])
    assert again.exit_code != 0 and "never overwritten" in str(again.exception)


def _small_animation(tmp_path) -> list[str]:
    return ["animate", _write(tmp_path, GOOD), "--frames", "2", "--warmup", "0", "--size", "8x8"]


@pytest.mark.parametrize("option, wrong, refused, reason", [
    ("--posing", "gpu", ["--posing", "device"], "reference declares no device posing"),
    ("--frame-graph", "yes", ["--mode", "fast", "--frame-graph", "on"],
     "needs frames posed on the device")])
def test_animate_checks_the_posing_and_frame_graph_choices(tmp_path, option, wrong, refused,
                                                           reason):
    args = _small_animation(tmp_path)
    bad = runner.invoke(app, [*args, "--out", str(tmp_path / "w.gif"), option, wrong])
    assert bad.exit_code != 0
    assert option in str(bad.exception) and f"'{wrong}'" in str(bad.exception)
    no = runner.invoke(app, [*args, "--out", str(tmp_path / "r.gif"), *refused])
    assert no.exit_code != 0 and reason in str(no.exception)


def test_animate_records_where_it_posed(tmp_path):
    results = tmp_path / "host"
    done = runner.invoke(app, [*_small_animation(tmp_path), "--out", str(tmp_path / "h.gif"),
                               "--results", str(results)])
    assert done.exit_code == 0, done.output
    assert "posed on the host" in done.output
    manifest = json.loads((results / "frames.json").read_text())["manifest"]
    assert manifest["posing"] == "host" and manifest["frame_graph"] is False


@pytest.mark.parametrize("flag, ahead", [("--pose-ahead", True), ("--no-pose-ahead", False)])
def test_animate_poses_ahead_on_the_device_unless_told_not_to(tmp_path, monkeypatch, flag, ahead):
    """Posed on the device (Torch on the CPU), ``--no-pose-ahead`` reaches ``run_frames`` as
    ``pose_ahead=False`` (each frame then makes its own pose table) and the manifest says so."""
    pytest.importorskip("torch")
    import importlib

    command = importlib.import_module("framework.cli.commands.animate")
    passed, run_frames = [], command.run_frames

    def spying(*args, **kwargs):
        passed.append(kwargs["pose_ahead"])
        return run_frames(*args, **kwargs)

    monkeypatch.setattr(command, "run_frames", spying)
    results = tmp_path / "posed"
    done = runner.invoke(app, [*_small_animation(tmp_path), "--out", str(tmp_path / "d.gif"),
                               "--backend", "torch", "--device", "cpu", "--posing", "device",
                               "--mode", "fast", "--results", str(results), flag])
    assert done.exit_code == 0, done.output
    manifest = json.loads((results / "frames.json").read_text())["manifest"]
    assert passed == [ahead] and manifest["pose_ahead"] is ahead
    assert manifest["posing"] == "device"


def test_animate_refuses_mp4_without_an_encoder(tmp_path, monkeypatch):
    monkeypatch.setattr("framework.dynamic.movie.shutil.which", lambda name: None)
    result = runner.invoke(app, ["animate", _write(tmp_path, GOOD), "--out",
                                 str(tmp_path / "a.mp4"), "--results", str(tmp_path / "r")])
    assert result.exit_code != 0
    assert "ffmpeg" in str(result.exception)
    assert not (tmp_path / "r").exists()


def test_figure7_writes_the_png_and_the_report(tmp_path):
    png, report = tmp_path / "figures" / "figure7.png", tmp_path / "figure7.md"
    result = runner.invoke(app, ["figure7", "--bins", "4", "--many", "1/16", "--few", "1/4",
                                 "--size", "24", "--out", str(png), "--report", str(report)])
    assert result.exit_code == 0, result.output
    with Image.open(png) as image:
        assert image.size[0] == 3 * (24 + 6) + 6
    text = report.read_text()
    assert "(figures/figure7.png)" in text
    rows = [line for line in text.splitlines() if line.startswith("| (")]
    assert len(rows) == 3
    patches = [int(row.split("|")[5]) for row in rows]
    links = [int(row.split("|")[6]) for row in rows]
    assert patches[0] > patches[1] == patches[2]
    assert links[2] > links[1]


def test_figure7_runs_in_the_sparse_storage_with_the_dense_counts(tmp_path):
    """``--storage sparse`` keeps the panels' configurations (the same NP and NL as dense, the
    storage in the report's labels); an unknown storage names the option."""
    rows = {}
    for storage in ("dense", "sparse"):
        png, report = tmp_path / f"{storage}.png", tmp_path / f"{storage}.md"
        result = runner.invoke(app, ["figure7", "--bins", "4", "--many", "1/16", "--few",
                                     "1/4", "--size", "24", "--out", str(png), "--report",
                                     str(report), "--storage", storage])
        assert result.exit_code == 0, result.output
        rows[storage] = [line.split("|")[5:7] for line in report.read_text().splitlines()
                         if line.startswith("| (")]
    assert len(rows["dense"]) == 3 and rows["sparse"] == rows["dense"]
    assert "storage=sparse" in (tmp_path / "sparse.md").read_text()
    bad = runner.invoke(app, ["figure7", "--out", str(tmp_path / "b.png"), "--storage", "x"])
    assert bad.exit_code != 0 and "--storage" in str(bad.exception)


def test_mp4_frames_go_to_ffmpeg_as_raw_rgb(tmp_path, monkeypatch):
    from framework.dynamic.movie import write_movie

    fake = tmp_path / "bin" / "ffmpeg"
    fake.parent.mkdir()
    fake.write_text('#!/bin/sh\nfor last; do :; done\ncat > "$last"\n')
    fake.chmod(0o755)
    monkeypatch.setenv("PATH", f"{fake.parent}:/usr/bin:/bin")
    frames = [np.full((4, 6, 3), k, dtype=np.uint8) for k in range(3)]
    out = write_movie(tmp_path / "a.mp4", frames, 10.0)
    assert out.read_bytes() == b"".join(f.tobytes() for f in frames)
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".a.mp4")]


def test_posing_ahead_gives_the_same_frames():
    from framework.core.config import LinkConfig
    from framework.core.registry import create_backend
    from framework.dynamic.frames import frame_camera, run_frames
    loaded = load_animated_scenario(DYNAMIC, frames=3)
    scenario = dataclasses.replace(loaded, config=LinkConfig(16, 1 / 4, "ar"), bounces=1,
                                   render=dataclasses.replace(loaded.render, width=24, height=20))
    backend = create_backend("reference", "cpu")
    runs = [run_frames(backend, scenario, 3, frame_camera(scenario), warmup=0, pose_ahead=ahead)
            for ahead in (True, False)]
    assert [r.t for r in runs[0]] == [r.t for r in runs[1]] and len(set(r.t for r in runs[0])) == 3
    for ahead, serial in zip(*runs):
        assert ahead.counts == serial.counts
        np.testing.assert_array_equal(ahead.pixels, serial.pixels)
    assert len({r.pixels.tobytes() for r in runs[0]}) == 3  # the frames differ: each was posed
    # every frame's pixels are its own row of one array made before the frames
    storage = runs[0][0].pixels.base
    assert storage is not None and storage.shape == (3, 20, 24, 3)
    assert all(r.pixels.base is storage for r in runs[0])
    assert not np.shares_memory(runs[0][0].pixels, runs[0][1].pixels)


def test_animate_runs_either_light_storage_with_the_same_frames(tmp_path):
    """``--storage sparse`` overrides the file's storage: the frames equal the dense ones
    within one level of 8 bits (the sparse light is the dense one up to float rounding), and
    the per-frame results' manifest records the storage; a storage that does not exist names the option."""
    frames = {}
    for storage in ("dense", "sparse"):
        out, results = tmp_path / f"{storage}.gif", tmp_path / storage
        done = runner.invoke(app, [*_small_animation(tmp_path), "--out", str(out),
                                   "--results", str(results), "--storage", storage])
        assert done.exit_code == 0, done.output
        frames[storage] = []
        with Image.open(out) as gif:
            for index in range(gif.n_frames):
                gif.seek(index)
                frames[storage].append(np.asarray(gif.convert("RGB"), dtype=np.int16))
        manifest = json.loads((results / "frames.json").read_text())["manifest"]
        assert manifest["storage"] == storage
    assert len(frames["dense"]) == len(frames["sparse"]) and frames["dense"][0].max() > 0
    for dense, sparse in zip(frames["dense"], frames["sparse"]):
        assert np.abs(dense - sparse).max() <= 1
    bad = runner.invoke(app, [*_small_animation(tmp_path), "--out", str(tmp_path / "b.gif"),
                              "--storage", "packed"])
    assert bad.exit_code != 0 and "--storage" in str(bad.exception)
    assert "'packed'" in str(bad.exception)
