"""Quality against ground truth: the metrics, the closed-box furnace against its analytic answer,
and the path-traced pipeline (Mitsuba 3) on a tiny scene."""

from __future__ import annotations

import dataclasses
import importlib.util
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from backends.reference import ReferenceBackend
from framework.cli.app import app
from framework.core.config import LinkConfig
from framework.core.geometry import SceneGeometry
from framework.core.image import first_hits
from framework.core.scene import Camera, Scene, load_scene
from framework.harness.quality.points import QualitySettings, run_configuration
from framework.harness.quality.metrics import block_means, compare_images

BOX = Path(__file__).resolve().parent.parent / "scenarios" / "scenes" / "cornell_box.yaml"
HAS_MITSUBA = importlib.util.find_spec("mitsuba") is not None
needs_mitsuba = pytest.mark.skipif(not HAS_MITSUBA, reason="mitsuba not installed "
                                   "(pip install 'linkbench[quality]')")
RHO, LE = 0.5, 1.0
INSIDE = Camera(position=(0.6, 0.6, 0.9), look_at=(0.2, 0.3, 0.0), vertical_fov_deg=70.0,
                width=24, height=24)


def _furnace() -> Scene:
    walls = load_scene(BOX).faces[:6]
    return Scene(faces=tuple(dataclasses.replace(f, albedo=(RHO,) * 3, emission=(LE,) * 3)
                             for f in walls), source="furnace")


def test_block_means_ignore_masked_pixels_and_keep_partial_tiles():
    values = np.arange(25, dtype=np.float64).reshape(5, 5)
    valid = np.ones((5, 5), dtype=bool)
    valid[0, 0] = False
    means, count = block_means(values, valid, 2)
    assert means.shape == (3, 3)
    assert count[0, 0] == 3 and means[0, 0] == pytest.approx((1 + 5 + 6) / 3)
    assert count[2, 2] == 1 and means[2, 2] == 24


def test_metrics_separate_noise_from_bias():
    rng = np.random.default_rng(7)
    reference = np.full((32, 32, 3), 0.5)
    face = np.zeros((32, 32), dtype=np.int64)
    valid = np.ones((32, 32), dtype=bool)
    noisy = reference * (1 + 0.2 * rng.standard_normal((32, 32, 1)))
    brighter = reference * 1.1
    brighter[:, 16:] = 0.5  # only the left half is 10 % too bright
    quiet = compare_images(noisy, reference, face, valid, ("wall",), 16)
    biased = compare_images(brighter, reference, face, valid, ("wall",), 16)
    assert abs(quiet.bias) < 0.02 and quiet.error < 0.03  # block means average the noise
    assert biased.error == pytest.approx(0.05) and biased.bias == pytest.approx(0.05)
    assert biased.per_face["wall"] == pytest.approx(0.05)
    assert biased.error_image[0, 0] == pytest.approx(0.1) and biased.error_image[0, 31] == 0


@pytest.mark.parametrize("method, config, limit", [
    ("ar", LinkConfig(256, 1 / 256, "ar"), 0.01),
    ("iv", LinkConfig(64, 1 / 16, "iv"), 0.03),
])
def test_closed_box_furnace_against_its_analytic_answer(method, config, limit):
    """Every wall emits Le and reflects rho: after K bounces the exact image is the constant
    Le (1 + rho + ... + rho^K)."""
    scene, bounces = _furnace(), 12
    exact = LE * sum(RHO ** i for i in range(bounces + 1))
    image = run_configuration(ReferenceBackend(), scene, INSIDE, config, bounces,
                              QualitySettings())[0]
    hits = first_hits(SceneGeometry.build(scene, config), INSIDE)
    metrics = compare_images(image, np.full_like(image, exact), hits.face, hits.face >= 0,
                             tuple(f.name for f in scene.faces), 8)
    assert metrics.error < limit
    assert len(metrics.per_face) == 3  # floor, back and left are in view


@needs_mitsuba
def test_path_traced_furnace_follows_the_series_of_its_depth():
    from framework.harness.quality.pathtraced import render_mitsuba

    scene = _furnace()
    camera = dataclasses.replace(INSIDE, width=8, height=8)
    for depth in (1, 3):
        image = render_mitsuba(scene, camera, 16, depth).radiance
        assert image.mean() == pytest.approx(sum(RHO ** i for i in range(depth)), rel=0.01)


@needs_mitsuba
def test_path_tracer_sees_what_linkbench_sees():
    """Camera convention: the pixels where the path tracer shows the light are those whose
    centre linkbench's rays send to the light (the front wall, seen from behind, is clipped)."""
    from framework.harness.quality.pathtraced import render_mitsuba

    scene = load_scene(BOX)
    camera = dataclasses.replace(scene.camera, width=32, height=32)
    traced = render_mitsuba(scene, camera, 4, 1)
    hits = first_hits(SceneGeometry.build(scene, LinkConfig(64, 1.0)), camera)
    bright = traced.radiance.sum(axis=-1) > 1.0
    assert not traced.occluded.any()
    assert (bright == (hits.light >= 0)).mean() > 0.99
    assert bright[hits.light >= 0].all()


@needs_mitsuba
def test_quality_command_on_a_tiny_scene(tmp_path, monkeypatch):
    monkeypatch.setenv("LINKBENCH_CACHE", str(tmp_path / "cache"))
    args = ["quality", str(BOX), "--method", "ar,iv", "--bins", "64", "--amin", "1/16",
            "--bounces", "0,1", "--samples", "16", "--size", "16x16", "--block", "4",
            "--out", str(tmp_path / "report")]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    assert result.output.count("error") == 4
    table = (tmp_path / "report" / "quality.md").read_text()
    assert "Mitsuba 3 path tracer, scalar_rgb, 16 spp, 16 x 16" in table
    assert (tmp_path / "report" / "pareto.png").stat().st_size > 1000
    cached = sorted((tmp_path / "cache" / "pathtraced").glob("*.npz"))
    assert len(cached) == 2  # depth 2 and depth 3, once each
    again = CliRunner().invoke(app, args + ["--force"])
    assert again.exit_code == 0 and again.output.replace("\n", "").count("error") == 4
    assert sorted((tmp_path / "cache" / "pathtraced").glob("*.npz")) == cached


def test_quality_command_says_how_to_install_mitsuba(monkeypatch):
    import framework.harness.quality.pathtraced as pathtraced

    def missing(name: str):
        raise ModuleNotFoundError(f"No module named {name!r}", name=name)

    monkeypatch.setattr(pathtraced.importlib, "import_module", missing)
    result = CliRunner().invoke(app, ["quality", str(BOX), "--bins", "64", "--amin", "1/16"])
    assert result.exit_code == 2
    assert "pip install 'linkbench[quality]'" in result.output


def test_quality_command_names_a_bad_option():
    result = CliRunner().invoke(app, ["quality", str(BOX), "--bins", "64,x"])
    assert result.exit_code != 0
    assert "--bins" in str(result.exception) + result.output
