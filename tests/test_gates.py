"""Every measured mode is gated against the reference; the reference is computed once."""

from __future__ import annotations

import dataclasses
import textwrap

import numpy as np
import pandas as pd
import pytest

from framework.core.config import LinkConfig
from framework.core.errors import ConfigError
from framework.core.geometry import SceneGeometry
from framework.core.stages import StageGroup
from framework.harness.gate import reference_cache
from framework.harness.measure.point import measure_point
from framework.harness.gate.reference_cache import ReferenceResults
from framework.harness.results.directory import RunDirectory
from framework.harness.sweep.runner import Job, Sweep, Target, sweep_jobs
from framework.harness.sweep.scenario import Measure, load_scenario
from tests.conftest import CORNELL_BOX, cornell_box
from tests.fakes import FusedReference

TINY = LinkConfig(16, 1 / 4, "ar", 0)
MODES = Measure(modes=("staged", "refinement", "fast"), warmup=0, repeats=1)


class WrongFusedCreation(FusedReference):
    """The fused LINK_CREATION path returns its largest recoded weight 10 % off; every staged stage
    and the fused refinement are exact."""

    def fused(self, group: StageGroup):
        path = super().fused(group)
        if group is not StageGroup.LINK_CREATION:
            return path

        def perturbed(scene):
            links, tree, recoded, rounds = path(scene)
            weight = np.array(recoded.weight, copy=True)
            weight[np.argmax(weight)] *= 1.1  # a weight that is not zero
            return links, tree, dataclasses.replace(recoded, weight=weight), rounds
        return perturbed


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv(reference_cache.CACHE_VARIABLE, str(tmp_path / "cache"))
    return tmp_path / "cache"


def _geometry() -> SceneGeometry:
    return SceneGeometry.build(cornell_box(), TINY)


def test_every_mode_is_gated_and_a_wrong_fused_path_is_a_mismatch(cache):
    references = ReferenceResults()
    good = measure_point(FusedReference(), _geometry(), MODES, references.links)
    assert set(good.gates) == {"first", "staged", "refinement", "fast"}
    assert good.comparison.ok, good.comparison
    bad = measure_point(WrongFusedCreation(), _geometry(), MODES, references.links)
    assert {n for n, g in bad.gates.items() if not g.ok} == {"fast"}
    assert not bad.comparison.ok
    assert any(note.startswith("fast: recoded.weight") for note in bad.comparison.notes)
    assert references.computed == 1  # one reference for both backends and all four gates


def test_modes_that_made_the_same_result_are_compared_once(cache, monkeypatch):
    """The reference backend's four modes make one result: it is compared once, and each mode
    keeps its own gate (its notes a list of its own)."""
    from framework.harness.measure import point

    calls = []
    compare = point.compare_link_creation
    monkeypatch.setattr(point, "compare_link_creation",
                        lambda *a, **k: calls.append(1) or compare(*a, **k))
    good = measure_point(FusedReference(), _geometry(), MODES, ReferenceResults().links)
    assert len(calls) == 1 and set(good.gates) == {"first", "staged", "refinement", "fast"}
    bad = measure_point(WrongFusedCreation(), _geometry(), MODES, ReferenceResults().links)
    assert len(calls) == 3   # fast made another result
    notes = [id(gate.notes) for gate in bad.gates.values()]
    assert len(set(notes)) == len(notes)


def _scenario(tmp_path, devices: str = "[cpu]", modes: str = "[staged, fast]"):
    path = tmp_path / "s.yaml"
    path.write_text(textwrap.dedent(f"""\
        name: s
        scene: {CORNELL_BOX}
        axes: {{bins: [16], a_min: [1/4], method: [ar], backend: [reference], device: {devices}}}
        measure: {{modes: {modes}, warmup: 0, repeats: 1}}
        """))
    return path


def test_the_sweep_marks_a_wrong_fast_path_mismatch_whatever_staged_says(tmp_path, cache,
                                                                         monkeypatch):
    scenario = load_scenario(_scenario(tmp_path))
    run_dir = RunDirectory(tmp_path / "run")
    run_dir.create({"run_id": "r"})
    sweep = Sweep(scenario, run_dir, "r")
    monkeypatch.setattr(sweep, "backend", lambda target: WrongFusedCreation())
    job = sweep_jobs(scenario)[0]  # on the reference, which the sweep does not gate: rename it
    job = Job(job.point, Target("fused-reference", job.target.device))
    summary = sweep.run_job(job)
    assert summary["status"] == "mismatch"
    assert summary["gates"] == "first=ok;staged=ok;fast=mismatch"
    assert run_dir.read_points()[1]["gates"].tolist() == [summary["gates"]]


def test_reference_results_are_kept_on_disk_and_reused(cache):
    geometry = _geometry()
    first = ReferenceResults()
    want = first.links(geometry)
    light = first.light(geometry.scene, geometry.config, 2)
    assert first.computed == 2 and len(list(cache.glob("*.npz"))) == 2
    second = ReferenceResults()  # a new process: read from disk, nothing computed
    got = second.links(geometry)
    assert second.computed == 0
    assert got.links.as_set() == want.links.as_set()
    np.testing.assert_array_equal(got.recoded.weight, want.recoded.weight)
    np.testing.assert_array_equal(second.light(geometry.scene, geometry.config, 2).exitant,
                                  light.exitant)
    other = SceneGeometry.build(cornell_box(), LinkConfig(16, 1 / 4, "iv", 0))
    second.links(other)
    assert second.computed == 1  # another configuration is another key


def test_a_damaged_cache_file_is_computed_again(cache):
    geometry = _geometry()
    ReferenceResults().links(geometry)
    for path in cache.glob("*.npz"):
        path.write_bytes(b"not a zip file")
    again = ReferenceResults()
    assert len(again.links(geometry).links) > 0 and again.computed == 1


def test_cold_cache_flushes_before_every_repetition_and_rows_say_so(cache):
    flushes = []

    class Counting(FusedReference):
        def cache_flusher(self, nbytes):
            assert nbytes >= 50 * 2 ** 20  # more than an H100's L2
            return lambda: flushes.append(nbytes)

    measure = Measure(modes=("staged", "fast"), warmup=1, repeats=3, cache="cold")
    m = measure_point(Counting(), _geometry(), measure, None)
    rows = pd.DataFrame(m.rows)
    measured = rows[rows["phase"] == "measure"]
    assert set(measured["cache"]) == {"cold"} and len(flushes) == 2 * 3  # not the warm-ups
    warm = measure_point(Counting(), _geometry(), Measure(modes=("staged",), repeats=2), None)
    assert set(pd.DataFrame(warm.rows)["cache"]) == {"warm"} and len(flushes) == 6


def test_a_device_whose_cache_cannot_be_flushed_is_measured_warm_with_a_note(cache):
    class NoFlush(FusedReference):
        def cache_flusher(self, nbytes):
            return None

    m = measure_point(NoFlush(), _geometry(), Measure(repeats=1, cache="cold"), None)
    assert set(pd.DataFrame(m.rows)["cache"]) == {"warm"}
    assert any("cannot flush" in note for note in m.notes)


def test_the_default_flush_writes_host_memory_on_cpu_devices():
    flush = FusedReference().cache_flusher(1 << 20)
    assert flush is not None
    flush()


@pytest.mark.parametrize("measure, key", [("{modes: [staged, staged]}", "measure.modes[1]"),
                                          ("{cache: lukewarm}", "measure.cache")])
def test_bad_modes_and_cache_are_refused(tmp_path, measure, key):
    path = tmp_path / "s.yaml"
    path.write_text(textwrap.dedent(f"""\
        scene: {CORNELL_BOX}
        axes: {{bins: [16], a_min: [1/4], method: [ar], backend: [reference]}}
        measure: {measure}
        """))
    with pytest.raises(ConfigError) as error:
        load_scenario(path)
    assert error.value.key == key


def test_a_device_matched_by_kind_and_by_name_is_one_job(tmp_path):
    jobs = sweep_jobs(load_scenario(_scenario(tmp_path, devices="[cpu, all]")))
    assert len(jobs) == len({job.ident for job in jobs}) == 1


def test_a_retrace_of_the_same_links_is_shared_while_it_lives():
    """Two modes of a point with the same traced links share one retrace; a released one is
    made again."""
    import gc

    from backends.reference import ReferenceBackend
    from framework.harness.gate.retrace import retrace
    from framework.harness.measure.runs import link_creation

    geometry = _geometry()
    host = link_creation(ReferenceBackend(), geometry.scene, geometry.config)[1]
    sender, receiver = (np.asarray(a, dtype=np.int64)
                        for a in (host.links.sender, host.links.receiver))
    first = retrace(geometry, sender, receiver)
    assert retrace(geometry, sender.copy(), receiver.copy()) is first
    assert retrace(_geometry(), sender, receiver) is not first   # another geometry object
    del first
    gc.collect()
    again = retrace(geometry, sender, receiver)
    assert again.host.links.as_set() == host.links.as_set()
