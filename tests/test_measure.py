"""The harness's measurement: repetitions to a count or a noise target, light rows, gates, hooks."""

from __future__ import annotations

import textwrap
from dataclasses import replace

import numpy as np
import pandas as pd
import pytest

from backends.reference import ReferenceBackend
from framework.core.config import LinkConfig
from framework.core.errors import ConfigError
from framework.core.geometry import SceneGeometry
from framework.core.outputs import LightField
from framework.core.stages import StageGroup
from framework.harness.measure.point import measure_point
from framework.harness.measure.light import PROBE_RUNS
from framework.harness.measure.repetition import LINK_CREATION, enough_repeats, relative_iqr, repeat
from framework.harness.results.directory import RunDirectory
from framework.harness.sweep.runner import Sweep, sweep_jobs
from framework.harness.measure.runs import link_creation
from framework.harness.sweep.scenario import Measure, load_scenario
from tests.conftest import CORNELL_BOX, cornell_box

TINY = LinkConfig(16, 1 / 4, "ar", 0)
LIGHT = Measure(modes=("staged", "fast"), warmup=0, repeats=2, bounces=2, check=True)


def _geometry(config: LinkConfig = TINY) -> SceneGeometry:
    return SceneGeometry.build(cornell_box(), config)


def _reference(geometry: SceneGeometry):
    return link_creation(ReferenceBackend("cpu"), geometry.scene, geometry.config)[1]


def test_relative_iqr_matches_pandas_quantiles():
    values = [5.0, 1.0, 4.0, 2.0, 3.0, 10.0]
    series = pd.Series(values)
    expected = (series.quantile(0.75) - series.quantile(0.25)) / series.median()
    assert relative_iqr(values) == pytest.approx(expected)
    assert relative_iqr([7.0]) == 0.0


def test_repetitions_stop_at_the_noise_target_or_the_cap():
    measure = Measure(repeats=3, noise=0.1, max_repeats=10)
    sequence = iter([1.0, 5.0, 1.0, 1.0, 1.0] + [1.0] * 20)
    samples = repeat(lambda: {"total": next(sequence)}, measure, "total")
    # [1, 5, 1]: rel. IQR 2; [1, 5, 1, 1]: 1; [1, 5, 1, 1, 1]: 0 <= 0.1
    assert len(samples) == 5
    capped = replace(measure, max_repeats=4)
    sequence = iter([1.0, 5.0, 1.0, 1.0, 1.0])
    assert len(repeat(lambda: {"total": next(sequence)}, capped, "total")) == 4


def test_repetitions_honour_count_and_minimum_time():
    assert not enough_repeats([10.0, 10.0], Measure(repeats=3))
    assert enough_repeats([10.0, 10.0, 10.0], Measure(repeats=3))
    slow = Measure(repeats=1, min_time_s=0.05, max_repeats=100)
    assert not enough_repeats([10.0] * 4, slow)
    assert enough_repeats([10.0] * 5, slow)
    assert not enough_repeats([1.0, 3.0, 1.0], Measure(repeats=3, noise=0.2))
    assert enough_repeats([1.0, 3.0, 1.0], Measure(repeats=3, noise=0.2, max_repeats=3))


def _scenario_file(tmp_path, measure: str):
    path = tmp_path / "s.yaml"
    path.write_text(textwrap.dedent(f"""\
        name: s
        scene: {CORNELL_BOX}
        axes: {{bins: [16], a_min: [1/4], method: [ar], backend: [reference]}}
        measure: {measure}
        """))
    return path


@pytest.mark.parametrize("measure, key", [
    ("{noise: -0.1}", "measure.noise"), ("{noise: 1.5}", "measure.noise"),
    ("{noise: fast}", "measure.noise"), ("{noise: true}", "measure.noise"),
    ("{repeats: 5, max_repeats: 4}", "measure.max_repeats"),
    ("{max_repeats: 2.5}", "measure.max_repeats"), ("{noisy: 0.1}", "measure.noisy")])
def test_bad_measure_keys_name_the_file_and_key(tmp_path, measure, key):
    path = _scenario_file(tmp_path, measure)
    with pytest.raises(ConfigError) as error:
        load_scenario(path)
    assert error.value.key == key and str(path) in str(error.value)


def test_noise_and_max_repeats_are_parsed(tmp_path):
    measure = load_scenario(_scenario_file(tmp_path, "{noise: 0.05, max_repeats: 20}")).measure
    assert measure.noise == 0.05 and measure.max_repeats == 20
    default = load_scenario(_scenario_file(tmp_path, "{repeats: 3}")).measure
    assert default.noise is None and default.max_repeats >= 3


def test_light_rows_and_it_columns_are_recorded():
    m = measure_point(ReferenceBackend("cpu"), _geometry(), LIGHT, None)
    rows = pd.DataFrame(m.rows)
    measured = rows[rows["phase"] == "measure"]
    for mode in ("staged", "fast"):
        stages = set(measured[measured["mode"] == mode]["stage"])
        assert {LINK_CREATION, "IT1", "IT2", "gather", "push", "local", "pull"} <= stages
    its = measured[measured["stage"].isin(["IT1", "IT2"])].pivot_table(
        index=["mode", "repetition"], columns="stage", values="ms")
    assert (its["IT2"] >= its["IT1"]).all()  # cumulative
    assert set(rows["timing"]) == {"host_perf_counter"}
    first = rows[rows["phase"] == "first"]
    assert {"upload", "build", LINK_CREATION, "IT2"} <= set(first["stage"])
    probe = rows[rows["phase"] == "probe"]
    assert len(probe) == PROBE_RUNS and (probe["bytes"] > 0).all()


class _WrongLight(ReferenceBackend):
    """Reference results, but its exitant light is 10 % too bright."""

    def light_to_host(self, light, direct) -> LightField:
        field = super().light_to_host(light, direct)
        return LightField(field.incident, field.exitant * 1.1, field.direct)


def test_light_gate_catches_wrong_light():
    geometry = _geometry()
    good = measure_point(ReferenceBackend("cpu"), geometry, LIGHT, _reference)
    assert good.comparison.ok, good.comparison
    bad = measure_point(_WrongLight("cpu"), geometry, LIGHT, _reference)
    assert not bad.comparison.ok
    assert any(note.startswith("staged: light.exitant") for note in bad.comparison.notes)
    # every mode's light is gated, not only the first mode's
    assert {name for name, gate in bad.gates.items() if not gate.ok} == {"staged", "fast"}
    assert bad.gates["first"].ok


class _BrokenLight(ReferenceBackend):
    def gather(self, scene, recoded, state):
        raise RuntimeError("gather kernel failed")


def test_a_failing_light_stage_records_the_point_as_error(tmp_path, monkeypatch):
    scenario = load_scenario(_scenario_file(tmp_path, "{repeats: 1, warmup: 0, bounces: 1}"))
    run_dir = RunDirectory(tmp_path / "run")
    run_dir.create({"run_id": "r"})
    sweep = Sweep(scenario, run_dir, "r")
    monkeypatch.setattr(sweep, "backend", lambda target: _BrokenLight("cpu"))
    summary = sweep.run_job(sweep_jobs(scenario)[0])
    assert summary["status"] == "error" and "gather kernel failed" in summary["notes"]
    assert run_dir.read_points()[1]["status"].tolist() == ["error"]


class _Counting(ReferenceBackend):
    """Says what it moves and copies its own buffers for the bandwidth probe."""

    name = "counting"

    def __init__(self, device: str = "cpu"):
        super().__init__(device)
        self.copies = 0

    def bytes_moved(self, group, scene, counts):
        return {StageGroup.LINK_CREATION: 100 * counts.num_links,
                StageGroup.BOUNCE: 10 * counts.num_links}.get(group)

    def copy_probe(self, nbytes):
        source, target = np.ones(nbytes // 8), np.empty(nbytes // 8)

        def copy():
            self.copies += 1
            np.copyto(target, source)
        return copy


def test_backend_hooks_give_bytes_and_bandwidth():
    backend = _Counting()
    m = measure_point(backend, _geometry(), LIGHT, None)
    rows = pd.DataFrame(m.rows)
    nl = m.result.counts.num_links
    measured = rows[rows["phase"] == "measure"].set_index("stage")
    assert (measured.loc[LINK_CREATION, "bytes"] == 100 * nl).all()
    assert (measured.loc["IT2", "bytes"] == 2 * 10 * nl).all()
    assert measured.loc["oracle", "bytes"].isna().all()
    assert backend.copies == PROBE_RUNS + 1  # one untimed first touch


def test_a_failing_light_half_keeps_the_link_creation_rows(tmp_path, monkeypatch):
    """The point is an error, but what was measured before the light failed is kept."""
    import textwrap

    import pandas as pd
    from typer.testing import CliRunner

    from backends.reference import ReferenceBackend
    from framework.cli.app import app
    from tests.conftest import CORNELL_BOX

    def broken_gather(self, scene, recoded, state):
        raise RuntimeError("gather exploded")

    monkeypatch.setattr(ReferenceBackend, "gather", broken_gather)
    scenario = tmp_path / "s.yaml"
    scenario.write_text(textwrap.dedent(f"""\
        scene: {CORNELL_BOX}
        axes: {{bins: [16], a_min: [1/4], method: [ar], backend: [reference]}}
        measure: {{warmup: 0, repeats: 1, bounces: 1}}
        """))
    out = tmp_path / "run"
    result = CliRunner().invoke(app, ["run", str(scenario), "--out", str(out)])
    assert result.exit_code == 1, result.output  # a failed point fails the command
    summary = pd.read_csv(out / "summary.csv")
    assert summary["status"].tolist() == ["error"]
    assert "gather exploded" in summary["notes"][0]
    rows = pd.read_csv(out / "results.csv")
    assert "oracle" in set(rows["stage"])


def test_the_sweep_releases_backend_caches_before_every_point(tmp_path, monkeypatch):
    from framework.core.registry import get_backend
    from framework.harness.sweep.runner import Sweep, sweep_jobs, start_or_resume
    from framework.harness.sweep.scenario import load_scenario

    reference = get_backend("reference")
    calls = []
    monkeypatch.setattr(reference, "release_caches", lambda self: calls.append(self.device),
                        raising=False)
    scenario = load_scenario("scenarios/smoke.yaml")
    jobs = [j for j in sweep_jobs(scenario) if j.target.backend == "reference"]
    run_dir, run_id, _ = start_or_resume(scenario, tmp_path / "run", False, "test")
    sweep = Sweep(scenario, run_dir, run_id)
    for job in jobs:
        sweep.run_job(job)
    assert len(calls) == len(jobs) > 1


class _Metered(ReferenceBackend):
    """The reference with a simulated device memory: 50 B of scene, and per link creation
    (its ``mark_used_patches`` call) a transient of 100 B; the staged mode's warm-up keeps 30 B
    of results, the fast mode's warm-up keeps 70 B of plan after a 10 kB observation."""

    def __init__(self):
        super().__init__("cpu")
        self.used, self.high, self.calls = 50, 50, 0

    def memory_in_use_bytes(self):
        return self.used

    def peak_memory_bytes(self):
        return self.high

    def reset_peak_memory(self):
        self.high = self.used

    def mark_used_patches(self, scene, links):
        self.calls += 1
        kept, transient = {2: (30, 100), 5: (70, 10_000)}.get(self.calls, (0, 100))
        self.high = max(self.high, self.used + kept + transient)
        self.used += kept
        return super().mark_used_patches(scene, links)


def test_link_creation_memory_is_its_own_and_its_steady_state():
    """Calls: the first run, then staged (warm-up, 2 repetitions), then fast (the same): the
    LC peak is the fast repetitions' (the 10 kB warm-up observation is only in the point's
    peak), and what link creation owns excludes the scene and the staged results."""
    measure = Measure(modes=("staged", "fast"), warmup=1, repeats=2, bounces=0, check=False)
    m = measure_point(_Metered(), _geometry(), measure, None)
    assert m.lc_peak_bytes == 50 + 30 + 70 + 100
    assert m.lc_own_bytes == 70 + 100
    assert m.peak_bytes == 50 + 30 + 70 + 10_000


def test_a_command_line_override_replaces_its_own_axis_only(tmp_path):
    """``--device`` keeps the scenario's backends and ``--backend`` its devices."""
    from pathlib import Path

    from framework.harness.sweep.runner import planned_points

    shipped = Path("scenarios/storage.yaml")
    text = shipped.read_text().replace("backend: [all]", "backend: [warp]")
    assert "backend: [warp]" in text
    (tmp_path / "scenes").symlink_to(shipped.resolve().parent / "scenes")
    (tmp_path / "storage.yaml").write_text(text)
    scenario = load_scenario(str(tmp_path / "storage.yaml"))   # backend: [warp], device: [all]
    assert {p.backend for p in planned_points(scenario, devices=["cpu"])} == {"warp"}
    assert {p.device for p in planned_points(scenario, devices=["cpu"])} == {"cpu"}
    assert {p.device for p in planned_points(scenario, backends=["reference"])} == {"all"}
    both = planned_points(scenario, ["reference", "warp"], ["cpu"])
    assert len(both) == 2 * len(scenario.points) and len(set(both)) == len(both)
