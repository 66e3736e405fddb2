"""OpenCL's sparse light storage (docs/spec-choices.md, "Sparse light storage") against the
reference's dense light within the light gate's tolerance (AR and IV, push-down 0 and 1, the box
and a random scene, staged and fast), its fused bounce against its stages run one by one, and
its layout resolved once per state and link set, with no dense light arrays taken."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

pytest.importorskip("pyopencl")

from backends.opencl import OpenCLBackend, light_sparse, light_states
from framework.core.config import LinkConfig
from framework.core.randomscene import random_scene
from framework.core.registry import create_backend
from framework.core.stages import StageGroup
from framework.harness.gate.conformance import Comparison, compare_light
from framework.harness.measure.runs import light_run, link_creation
from tests.conftest import cornell_box
from tests.devices import usable, why_none

DEVICES = usable(OpenCLBackend)
BOUNCES = 3
CASES = [("box", LinkConfig(64, 1 / 16, "ar")), ("box", LinkConfig(64, 1 / 16, "iv")),
         ("box", LinkConfig(16, 1 / 64, "ar", push_down=1)),
         ("box", LinkConfig(16, 1 / 64, "iv", push_down=1)),
         ("3", LinkConfig(16, 1 / 32, "ar")), ("3", LinkConfig(16, 1 / 32, "iv")),
         ("3", LinkConfig(16, 1 / 64, "ar", push_down=1)),
         ("3", LinkConfig(16, 1 / 64, "iv", push_down=1))]


@pytest.fixture(scope="module")
def backend():
    if not DEVICES:
        pytest.skip(why_none(OpenCLBackend))
    return OpenCLBackend(DEVICES[0])


def _scene(key: str):
    return cornell_box() if key == "box" else random_scene(int(key))


@pytest.mark.parametrize("scene_key, config", CASES)
def test_the_sparse_light_is_the_reference_dense_light(backend, scene_key, config):
    want = light_run(create_backend("reference", "cpu"), _scene(scene_key), config,
                     BOUNCES).field
    sparse = dataclasses.replace(config, storage="sparse")
    for mode in ("staged", "fast"):
        got = light_run(backend, _scene(scene_key), sparse, BOUNCES, mode).field
        assert got.incident.shape == want.incident.shape
        result = compare_light(got, want, Comparison())
        assert result.ok, (mode, str(result))


def _counted(monkeypatch, module, name: str) -> list[int]:
    """A one-element list counting calls of ``module.name`` from now on."""
    calls, function = [0], getattr(module, name)

    def counted(*args, **kwargs):
        calls[0] += 1
        return function(*args, **kwargs)

    monkeypatch.setattr(module, name, counted)
    return calls


@pytest.mark.parametrize("method", ["ar", "iv"])
def test_the_fused_sparse_bounce_is_the_sparse_stages_run_one_by_one(backend, method,
                                                                     monkeypatch):
    """Three fused bounces give the light of three staged bounces; the layout is resolved once
    per state, and neither storage's light takes the dense state's pooled arrays."""
    config = LinkConfig(64, 1 / 64, method, storage="sparse")
    creation, _ = link_creation(backend, cornell_box(), config, "fast")
    scene, tree, recoded = creation.scene, creation.tree, creation.recoded
    layouts = _counted(monkeypatch, light_sparse, "sparse_layout")
    pooled = _counted(monkeypatch, light_states.StatePool, "take")
    direct = backend.direct_light(scene, tree)
    staged = backend.init_light(scene, tree, direct)
    for _ in range(BOUNCES):
        staged = backend.gather(scene, recoded, staged)
        staged = backend.push(scene, tree, staged)
        staged = backend.local(scene, tree, staged, direct)
        staged = backend.pull(scene, tree, staged)
    want = backend.light_to_host(staged, direct)
    fused, light = backend.fused(StageGroup.BOUNCE), backend.init_light(scene, tree, direct)
    for _ in range(BOUNCES):
        light = fused(scene, tree, recoded, light)
    got = backend.light_to_host(light, direct)
    assert layouts[0] == 2 and pooled[0] == 0
    for name in ("incident", "exitant"):
        scale = np.abs(getattr(want, name)).max()
        assert scale > 0
        np.testing.assert_allclose(getattr(got, name), getattr(want, name), rtol=1e-5,
                                   atol=1e-6 * scale, err_msg=name)


def test_the_initial_sparse_light_has_the_dense_shape(backend):
    config = LinkConfig(16, 1 / 16, "ar", storage="sparse")
    creation, _ = link_creation(backend, cornell_box(), config)
    scene, tree = creation.scene, creation.tree
    direct = backend.direct_light(scene, tree)
    field = backend.light_to_host(backend.init_light(scene, tree, direct), direct)
    assert field.incident.shape == field.exitant.shape == (tree.num_patches, 8, 3)
    assert not field.incident.any() and field.exitant.any()


@pytest.mark.parametrize("method", ["ar", "iv"])
def test_the_sparse_light_with_a_gpus_lanes_is_the_reference_dense_light(method, monkeypatch):
    """The per-patch kernels with a GPU's 32 lanes a patch (of which one does a sparse patch's
    single bin), forced on the CPU device."""
    from backends.opencl import device_runtime

    if not DEVICES:
        pytest.skip(why_none(OpenCLBackend))
    lanes = device_runtime.PATCH_LANES["gpu"]
    monkeypatch.setitem(device_runtime.PATCH_LANES, "cpu", lanes)
    backend = OpenCLBackend(DEVICES[0])
    assert backend.runtime.patch_lanes == lanes
    config = LinkConfig(64, 1 / 16, method)
    want = light_run(create_backend("reference", "cpu"), cornell_box(), config, BOUNCES).field
    got = light_run(backend, cornell_box(), dataclasses.replace(config, storage="sparse"),
                    BOUNCES, "fast").field
    result = compare_light(got, want, Comparison())
    assert result.ok, str(result)
