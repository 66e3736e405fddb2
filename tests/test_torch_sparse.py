"""Torch's sparse light storage (``backends.torch.light_sparse``) against Torch's dense light:
the same light within float32 rounding, staged and in the fused bounce (which runs the sparse
stages, never the dense bounce), on every usable device and on the CPU with CUDA's padded light
pool and slotted bounce, and the same rendered images, of one light and of a moving scene's
frames."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

pytest.importorskip("torch")

from backends.torch import fast, light, light_bounce, light_sparse, light_storage
from backends.torch.backend import TorchBackend
from framework.core.config import LinkConfig
from framework.core.randomscene import random_scene
from framework.dynamic.frames import frame_camera, run_frames
from framework.harness.measure.runs import light_run
from framework.harness.sweep.animation_file import load_animated_scenario
from framework.toolkit import StageGroup
from tests.conftest import ROOT, cornell_box
from tests.devices import usable

BOUNCES = 3
CASES = [("box", LinkConfig(64, 1 / 64, "ar")), ("box", LinkConfig(64, 1 / 64, "iv", push_down=1)),
         ("3", LinkConfig(16, 1 / 64, "ar", push_down=1)), ("3", LinkConfig(16, 1 / 64, "iv"))]
FLOAT32_SUMS = 1e-6  # of the largest value: float32 sums in another order (observed < 1e-7)


def _scene(key: str):
    return cornell_box() if key == "box" else random_scene(int(key))


def _sparse(config: LinkConfig) -> LinkConfig:
    return dataclasses.replace(config, storage="sparse")


def _cuda_like_backend() -> TorchBackend:
    """A CPU backend with CUDA's slotted dense bounce and padded light pool."""
    backend = TorchBackend("cpu")
    backend.fused_paths[StageGroup.BOUNCE] = light_storage.StorageBounce(
        fast.FusedBounce(slots=True))
    backend.light_states = light.StatePool(padded=True)
    return backend


BACKENDS = [*usable(TorchBackend), "cpu-like-cuda"]


@pytest.mark.parametrize("mode", ["staged", "fast"])
@pytest.mark.parametrize("scene_key, config", CASES)
@pytest.mark.parametrize("device", BACKENDS)
def test_the_sparse_light_is_the_dense_light_within_float32_rounding(device, scene_key, config,
                                                                    mode):
    backend = _cuda_like_backend() if device == "cpu-like-cuda" else TorchBackend(device)
    dense = light_run(backend, _scene(scene_key), config, BOUNCES, mode).field
    run = light_run(backend, _scene(scene_key), _sparse(config), BOUNCES, mode)
    assert isinstance(run.light.light, light_sparse.TorchSparseLight)
    for name in ("incident", "exitant", "direct"):
        want, got = getattr(dense, name), getattr(run.field, name)
        scale = np.abs(want).max()
        assert got.shape == want.shape and scale > 0, name
        assert np.abs(got - want).max() <= FLOAT32_SUMS * scale, name


def test_the_fused_bounce_of_a_sparse_light_runs_the_sparse_stages(monkeypatch):
    """A sparse state never reaches the dense fused bounce (which would read bins it lacks)."""
    def dense_bounce(*args):
        raise AssertionError("the dense fused bounce ran on a sparse light")

    monkeypatch.setattr(light_bounce, "bounce_into", dense_bounce)
    calls = []
    gather = light_sparse.gather
    monkeypatch.setattr(light_sparse, "gather", lambda *a: calls.append(1) or gather(*a))
    light_run(TorchBackend("cpu"), cornell_box(), _sparse(LinkConfig(16, 1 / 16, "ar")), 2,
              "fast")
    assert len(calls) == 2


@pytest.mark.parametrize("mode", ["staged", "fast"])
def test_the_frames_of_a_moving_scene_in_the_sparse_storage_are_the_dense_frames(mode):
    """Every frame makes a new link set on a new tree, so a new sparse state and layout; its
    pixels are the dense storage's within one level."""
    loaded = load_animated_scenario(ROOT / "scenarios" / "dynamic.yaml", frames=3)
    pixels = []
    for storage in ("dense", "sparse"):
        scenario = dataclasses.replace(
            loaded, bounces=2, config=LinkConfig(16, 1 / 64, "ar", storage=storage),
            render=dataclasses.replace(loaded.render, width=32, height=24))
        frames = run_frames(TorchBackend("cpu"), scenario, 3, frame_camera(scenario), mode)
        pixels.append(np.stack([np.asarray(f.pixels, dtype=np.int32) for f in frames]))
    assert pixels[0].shape == pixels[1].shape and pixels[0].max() > 0
    assert np.abs(pixels[1] - pixels[0]).max() <= 1
