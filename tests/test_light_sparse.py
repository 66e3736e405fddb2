"""The sparse light storage against the dense bins (docs/spec-choices.md, "Sparse light
storage"): the same exitant light (and the host's rebuilt incident light) within float64
rounding on the reference backend, its layout's consistency rule, and the refusal of a backend
that does not keep it."""

from __future__ import annotations

import dataclasses
import textwrap

import numpy as np
import pytest

from backends.reference import light_sparse
from backends.reference.backend import ReferenceBackend
from framework.core.config import LinkConfig
from framework.core.errors import ConfigError, StorageUnsupportedError
from framework.core.outputs import CompactTree, RecodedLinks
from framework.core.randomscene import random_scene
from framework.core.registry import create_backend
from framework.flow.sparse_layout import LOSER, NONE, sparse_layout
from framework.harness.gate import reference_cache
from framework.harness.gate.conformance import Comparison, compare_light
from framework.harness.measure.runs import light_run
from framework.harness.results.directory import RunDirectory
from framework.harness.sweep.runner import Sweep, sweep_jobs
from framework.harness.sweep.scenario import load_scenario
from framework.toolkit import Capabilities, RenderOptions
from tests.conftest import CORNELL_BOX, cornell_box

BOUNCES = 3
CASES = [("box", LinkConfig(64, 1 / 16, "ar")), ("box", LinkConfig(64, 1 / 16, "iv")),
         ("box", LinkConfig(64, 1 / 64, "ar", push_down=1)),
         ("2", LinkConfig(16, 1 / 64, "iv", push_down=2)), ("2", LinkConfig(64, 1 / 64, "ar")),
         ("5", LinkConfig(36, 1 / 32, "iv")), ("open_box", LinkConfig(4, 1 / 16, "ar")),
         ("open_box", LinkConfig(36, 1 / 16, "iv"))]
ROUNDING = 1e-12  # of the largest value: float64 sums in another order


def _scene(key: str):
    if key == "open_box":  # 15 faces: an odd NP, and with an odd k light of 2 (mod 4) bins
        box = cornell_box()
        return dataclasses.replace(box, faces=tuple(f for f in box.faces if f.name != "front"))
    return cornell_box() if key == "box" else random_scene(int(key))


@pytest.mark.parametrize("scene_key, config", CASES)
def test_sparse_light_is_the_dense_light(scene_key, config):
    backend = create_backend("reference", "cpu")
    dense = light_run(backend, _scene(scene_key), config, BOUNCES).field
    sparse = light_run(backend, _scene(scene_key), dataclasses.replace(config, storage="sparse"),
                       BOUNCES).field
    assert compare_light(sparse, dense, Comparison(), rtol=ROUNDING).ok
    scale = np.abs(dense.incident).max()
    assert scale > 0 and np.abs(sparse.incident - dense.incident).max() <= ROUNDING * scale


def _chain_tree() -> CompactTree:
    """One face: root 0, children 1-4, grandchildren 5-8 under patch 1."""
    parent = np.array([-1, 0, 0, 0, 0, 1, 1, 1, 1])
    level = np.array([0, 1, 1, 1, 1, 2, 2, 2, 2])
    first_child = np.array([1, 5, -1, -1, -1, -1, -1, -1, -1])
    return CompactTree(np.arange(9), level, parent, first_child)


def test_iv_layout_keeps_the_shortest_link_on_the_way_down_ties_to_the_deepest():
    half = 2
    # bin 0: root (dist 2) > patch 1 (dist 1, wins) > patch 5 (dist 1: a tie, wins) and patch 6
    # (dist 3, loses); bin 1: patch 7 alone.
    dst = np.array([0 * half, 1 * half, 5 * half, 6 * half, 7 * half + 1])
    dist = np.array([2.0, 1.0, 1.0, 3.0, 5.0])
    links = RecodedLinks(np.zeros(5, np.int64), dst, np.zeros(5, np.int8), np.ones(5), dist)
    layout = sparse_layout(_chain_tree(), links, half, "iv")
    assert layout.replaced.tolist() == [NONE, 0, 1, LOSER, NONE]


def test_iv_layout_refuses_links_that_are_not_reduced():
    links = RecodedLinks(np.zeros(2, np.int64), np.array([3, 3]), np.zeros(2, np.int8),
                         np.ones(2), np.ones(2))
    with pytest.raises(ValueError, match="more than one link"):
        sparse_layout(_chain_tree(), links, 2, "iv")


def test_ar_relay_weights_ancestors_by_one_and_descendants_by_area():
    half = 1
    # antiradiance sender: patch 1; received: root 0, patch 1 itself, grandchild 5.
    dst = np.array([0, 1, 5])
    links = RecodedLinks(np.array([1, 2, 3]), dst, np.array([1, 0, 0], np.int8), np.ones(3),
                         np.ones(3))
    layout = sparse_layout(_chain_tree(), links, half, "ar")
    assert layout.senders.tolist() == [1]
    pairs = sorted(zip(layout.received[layout.relay_received].tolist(),
                       layout.relay_factor.tolist()))
    assert pairs == [(0, 1.0), (1, 1.0), (5, 0.25)]


class DenseOnly(ReferenceBackend):
    name = "dense-only"
    capabilities = Capabilities(float64=True, atomics=False)


def test_a_backend_without_the_sparse_storage_refuses_it():
    config = LinkConfig(16, 1 / 4, "ar", storage="sparse")
    with pytest.raises(StorageUnsupportedError, match="'dense-only'.*'sparse'"):
        light_run(DenseOnly(), cornell_box(), config, 1)


def test_an_unknown_storage_is_a_config_error():
    with pytest.raises(ConfigError, match="storage"):
        LinkConfig(16, 1 / 4, "ar", storage="packed")


BACKEND_CASES = [("box", LinkConfig(64, 1 / 16, "ar")), ("box", LinkConfig(64, 1 / 16, "iv")),
                 ("box", LinkConfig(64, 1 / 64, "iv", push_down=1)),
                 ("3", LinkConfig(16, 1 / 64, "ar", push_down=1)),
                 ("2", LinkConfig(16, 1 / 64, "iv", push_down=2)),
                 ("open_box", LinkConfig(36, 1 / 16, "ar"))]


@pytest.mark.parametrize("scene_key, config", BACKEND_CASES)
def test_a_backend_keeps_the_sparse_light_or_refuses_it(other_backend_device, scene_key,
                                                        config):
    """Where a backend declares the sparse storage its light (staged and, where it has one, the
    fused bounce) is the reference's dense light within the light gate's tolerance; where it
    does not, asking for it is an error naming the backend."""
    backend = create_backend(*other_backend_device)
    sparse = dataclasses.replace(config, storage="sparse")
    if "sparse" not in backend.capabilities.storages:
        with pytest.raises(StorageUnsupportedError, match=repr(backend.name)):
            light_run(backend, _scene(scene_key), sparse, 1)
        return
    want = light_run(create_backend("reference", "cpu"), _scene(scene_key), config,
                     BOUNCES).field
    for mode in ("staged", "fast") if backend.capabilities.fused else ("staged",):
        got = light_run(backend, _scene(scene_key), sparse, BOUNCES, mode).field
        result = compare_light(got, want, Comparison())
        assert result.ok, (mode, str(result))


@pytest.mark.parametrize("method", ["ar", "iv"])
def test_a_sparse_light_renders_as_the_dense_light(backend_device, method):
    """Render (flat and smooth) and the displayed image read a sparse state's Lout (one value
    a patch) as the dense state's (n/2 bins a patch): the same image within float32 rounding
    of the light, with no NaN, on every backend that keeps the sparse storage."""
    backend = create_backend(*backend_device)
    if "sparse" not in backend.capabilities.storages:
        pytest.skip(f"{backend.name} keeps only the dense storage")
    config = LinkConfig(64, 1 / 16, method)
    camera = dataclasses.replace(cornell_box().camera, width=40, height=30)
    runs = {storage: light_run(backend, cornell_box(), dataclasses.replace(
        config, storage=storage), BOUNCES) for storage in ("dense", "sparse")}
    for smooth in (False, True):
        dense, sparse = (backend.render(run.creation.scene, run.creation.tree, run.light.light,
                                        camera, RenderOptions(smooth=smooth))
                         for run in (runs["dense"], runs["sparse"]))
        assert sparse.shape == dense.shape == (30, 40, 3) and dense.max() > 0
        assert np.isfinite(sparse).all()
        np.testing.assert_allclose(sparse, dense, rtol=1e-4, atol=1e-5 * dense.max())
    shown = [backend.render_display(run.creation.scene, run.creation.tree, run.light.light,
                                    camera, RenderOptions(), exposure=1.5)
             for run in (runs["dense"], runs["sparse"])]
    assert np.abs(shown[0].astype(np.int16) - shown[1]).max() <= 1 and shown[0].max() > 0


def test_the_sweep_gates_the_reference_sparse_light_against_the_dense(tmp_path, monkeypatch):
    """The reference's sparse points are gated (its dense ones are the definition), and a
    sparse light 1 % too bright is a mismatch."""
    monkeypatch.setenv(reference_cache.CACHE_VARIABLE, str(tmp_path / "cache"))
    path = tmp_path / "s.yaml"
    path.write_text(textwrap.dedent(f"""\
        name: s
        scene: {CORNELL_BOX}
        axes: {{bins: [16], a_min: [1/4], method: [ar], storage: [dense, sparse],
                backend: [reference], device: [cpu]}}
        measure: {{modes: [staged], warmup: 0, repeats: 1, bounces: 2}}
        """))
    scenario = load_scenario(path)
    run_dir = RunDirectory(tmp_path / "run")
    run_dir.create({"run_id": "r"})
    sweep = Sweep(scenario, run_dir, "r")
    jobs = {job.point.config.storage: job for job in sweep_jobs(scenario)}
    dense, sparse = sweep.run_job(jobs["dense"]), sweep.run_job(jobs["sparse"])
    assert (dense["storage"], dense["gates"], dense["status"]) == ("dense", "", "ok")
    assert (sparse["storage"], sparse["gates"]) == ("sparse", "first=ok;staged=ok")
    assert sparse["point"] == dense["point"] + "-sparse"
    assert 0 < sparse["light_MB_sparse"] < sparse["light_MB_dense"] == dense["light_MB_dense"]
    local = light_sparse.local
    monkeypatch.setattr(light_sparse, "local", lambda *args: dataclasses.replace(
        local(*args), exitant=local(*args).exitant * 1.01))
    wrong = sweep.measure_job(jobs["sparse"]).summary
    assert wrong["status"] == "mismatch" and "light.exitant" in wrong["notes"]
