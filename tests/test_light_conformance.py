"""Every backend's light half against the reference: light fields after 3 bounces and images.

Light fields are compared with framework.harness.gate.conformance.compare_light (exitant and direct light
within 2e-3 of the reference's largest value). Images may differ where a float32 ray lands on
the other side of a patch edge, so only a small fraction of pixels may differ.
"""

from __future__ import annotations

import dataclasses
import functools

import numpy as np
import pytest

from framework.core.config import LinkConfig
from framework.core.randomscene import random_scene
from framework.core.registry import create_backend
from framework.core.stages import RenderOptions
from framework.harness.gate.conformance import Comparison, compare_light, compare_trees
from framework.harness.measure.runs import LightRun, light_run
from tests.conftest import cornell_box

BOUNCES = 3
CASES = [("box", LinkConfig(64, 1 / 16, "ar")), ("box", LinkConfig(64, 1 / 16, "iv")),
         ("2", LinkConfig(64, 1 / 64, "ar")), ("2", LinkConfig(64, 1 / 64, "iv"))]
IMAGE_SIZE = 48
PIXEL_RTOL = 5e-3           # of the reference image's largest face value
PIXEL_MISMATCH_FRACTION = 0.02


# An odd k (bins 4, 36, ...) gives n/2 = 2 k^2 front bins, twice an odd number: the open box
# (no front wall, 15 faces, so an odd NP) then has light arrays of NP n/2 = 2 (mod 4) elements.
ODD_K_CASES = [(scene, LinkConfig(bins, 1 / 16, method)) for scene in ("box", "open_box")
               for bins in (4, 36) for method in ("ar", "iv")]


def _scene(scene_key: str):
    if scene_key == "open_box":
        box = cornell_box()
        return dataclasses.replace(box, faces=tuple(f for f in box.faces if f.name != "front"))
    return cornell_box() if scene_key == "box" else random_scene(int(scene_key))


def _run(name: str, device: str, scene_key: str, config: LinkConfig):
    backend = create_backend(name, device)
    return backend, light_run(backend, _scene(scene_key), config, BOUNCES)


@functools.cache
def reference(scene_key: str, config: LinkConfig) -> tuple:
    return _run("reference", "cpu", scene_key, config)


def check_light(backend_device: tuple[str, str], scene_key: str, config: LinkConfig) -> Comparison:
    """Compares one backend's light field with the reference's; fails early on a differing
    compact tree (the light arrays would not line up)."""
    _, got = _run(*backend_device, scene_key, config)
    _, want = reference(scene_key, config)
    result = Comparison()
    if compare_trees(got.host.tree, want.host.tree, result):
        compare_light(got.field, want.field, result)
    return result


def _image(backend, run: LightRun, camera, smooth: bool) -> np.ndarray:
    created = run.creation
    return backend.render(created.scene, created.tree, run.light.light, camera,
                          RenderOptions(smooth=smooth))


def check_render(backend_device: tuple[str, str], smooth: bool) -> tuple[float, np.ndarray]:
    """Fraction of pixels of the canonical box (64 bins, 1/16, AR) differing from the
    reference by more than PIXEL_RTOL of its largest face value; and the backend's image."""
    config = LinkConfig(64, 1 / 16, "ar")
    camera = dataclasses.replace(cornell_box().camera, width=IMAGE_SIZE, height=IMAGE_SIZE)
    backend, got = _run(*backend_device, "box", config)
    ref_backend, want = reference("box", config)
    image, ref = _image(backend, got, camera, smooth), _image(ref_backend, want, camera, smooth)
    assert image.shape == ref.shape and image.dtype == np.float32
    scale = float(want.field.exitant.max())
    differ = np.abs(image.astype(np.float64) - ref).max(axis=-1) > PIXEL_RTOL * scale
    return float(differ.mean()), image


@pytest.mark.parametrize("scene_key, config", CASES,
                         ids=[f"{s}-{c.label().replace(' ', '_')}" for s, c in CASES])
def test_light_matches_reference(other_backend_device, scene_key, config):
    result = check_light(other_backend_device, scene_key, config)
    assert result.ok, str(result)


@pytest.mark.parametrize("scene_key, config", ODD_K_CASES,
                         ids=[f"{s}-{c.label().replace(' ', '_')}" for s, c in ODD_K_CASES])
def test_light_of_an_odd_k_matches_reference(other_backend_device, scene_key, config):
    result = check_light(other_backend_device, scene_key, config)
    assert result.ok, str(result)


@pytest.mark.parametrize("smooth", [False, True], ids=["flat", "smooth"])
def test_render_matches_reference(other_backend_device, smooth):
    fraction, _ = check_render(other_backend_device, smooth)
    assert fraction <= PIXEL_MISMATCH_FRACTION, f"{fraction:.3%} of pixels differ"


def test_render_display_is_the_tone_mapped_render(other_backend_device):
    """A backend's displayed image is ``tone_map`` of its own render, within one level (a
    device-side tone map rounds in float32 as the host's does, but may differ at a boundary)."""
    from framework.core.image import tone_map

    config = LinkConfig(64, 1 / 16, "ar")
    camera = dataclasses.replace(cornell_box().camera, width=IMAGE_SIZE, height=IMAGE_SIZE)
    backend, run = _run(*other_backend_device, "box", config)
    created, options = run.creation, RenderOptions(smooth=True)
    shown = backend.render_display(created.scene, created.tree, run.light.light, camera, options,
                                   exposure=1.5)
    want = tone_map(_image(backend, run, camera, smooth=True), 1.5)
    assert shown.shape == want.shape and shown.dtype == np.uint8
    assert np.abs(shown.astype(np.int16) - want).max() <= 1
    assert shown.max() > 0


@pytest.mark.parametrize("into", [False, True], ids=["new", "out"])
def test_the_reference_issues_its_displayed_pixels(into):
    """The default ``issue_display`` (the reference's) as every backend's below."""
    test_issued_pixels_are_the_displayed_ones(("reference", "cpu"), into)


@pytest.mark.parametrize("into", [False, True], ids=["new", "out"])
def test_issued_pixels_are_the_displayed_ones(other_backend_device, into):
    """``issue_display``'s read gives ``render_display``'s pixels, in the ``out`` array it is
    given (the frames' own, made before them) and in an array of their own otherwise."""
    config = LinkConfig(64, 1 / 16, "iv")
    camera = dataclasses.replace(cornell_box().camera, width=IMAGE_SIZE, height=IMAGE_SIZE // 2)
    backend, run = _run(*other_backend_device, "box", config)
    args = (run.creation.scene, run.creation.tree, run.light.light, camera, RenderOptions())
    shown = backend.render_display(*args, exposure=1.5)
    out = np.full((camera.height, camera.width, 3), 7, np.uint8) if into else None
    pixels = backend.issue_display(*args, exposure=1.5)(out)
    np.testing.assert_array_equal(pixels, shown)
    assert (pixels is out) == into
    again = backend.issue_display(*args, exposure=1.0)()
    assert not np.shares_memory(again, pixels), "the next read overwrote the pixels"
