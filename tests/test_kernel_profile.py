"""``linkbench profile`` (``framework.harness.measure.kernel_profile``): every phase is timed and, where
the backend's ``kernel_times`` sees the device (OpenCL events on PoCL), its kernels are listed;
the plan's steps are issued directly on every backend that plans link creation."""

from __future__ import annotations

import json

import pytest
from typer.testing import CliRunner

from framework.cli.app import app
from framework.cli.commands import profile as profile_command
from framework.core.config import LinkConfig
from framework.core.geometry import SceneGeometry
from framework.core.registry import available_backends, create_backend
from framework.core.stages import StageGroup
from framework.flow.pipeline import create_links, untimed
from framework.flow.schedule import ScheduledPlan
from framework.harness.measure.kernel_profile import PHASES, plan_steps, profile, summarise
from tests.conftest import cornell_box
from tests.devices import usable, why_none


def test_a_phase_sums_its_kernels_and_ranks_them_by_device_time():
    rows = [("recode", 2.0), ("oracle", 0.5), ("oracle", 0.75), ("x" * 100, 1.0), ("scan", 0.1)]
    row = summarise(3.5, rows, top=3)
    assert row["wall_ms"] == 3.5 and row["kernels"] == 5
    assert row["kernel_ms"] == pytest.approx(4.35)
    assert [(item["name"], item["calls"]) for item in row["top"]] == [
        ("recode", 1), ("oracle", 2), ("x" * 90, 1)]
    assert row["top"][1]["ms"] == pytest.approx(1.25)


def test_the_reference_times_no_kernels():
    backend = create_backend("reference", "cpu")
    with backend.kernel_times() as times:
        backend.upload(SceneGeometry.build(cornell_box(), LinkConfig(16, 1 / 4, "ar")))
    assert times == []
    assert plan_steps(backend, None) is None  # no planned link creation


def test_the_plans_steps_are_issued_directly(backend_device):
    """Where link creation is planned, ``plan_steps`` issues the cached plan's steps, all of
    them in the schedule's order."""
    backend = create_backend(*backend_device)
    if StageGroup.LINK_CREATION not in backend.capabilities.fused:
        pytest.skip(f"{backend_device[0]} plans no link creation")
    geometry = SceneGeometry.build(cornell_box(), LinkConfig(16, 1 / 16, "iv", 1))
    timer = untimed(backend)
    scene = create_links(backend, geometry, timer, "fast").scene
    create_links(backend, geometry, timer, "fast", scene)
    issue = plan_steps(backend, scene)
    if not isinstance(backend.fused(StageGroup.LINK_CREATION).cached(scene), ScheduledPlan):
        assert issue is None
        pytest.skip(f"{backend_device[0]}'s plan is not the framework's schedule: the profile "
                    "times its fast call")
    plan = issue.__self__
    plan.trace = ()
    issue()
    backend.synchronize()
    assert plan.trace == plan.schedule.steps


@pytest.mark.slow
def test_the_profile_of_the_dynamic_frame_lists_each_phase_and_its_kernels():
    pytest.importorskip("pyopencl")
    if "opencl" not in available_backends():
        pytest.skip("OpenCL backend unavailable")
    opencl = available_backends()["opencl"]
    if not usable(opencl, "cpu"):
        pytest.skip(why_none(opencl, "cpu"))
    result = profile("opencl", "cpu", "dynamic", reps=2)
    assert set(result["phases"]) == set(PHASES)
    for phase, row in result["phases"].items():
        assert row["wall_ms"] > 0, phase
        assert row["kernels"] > 0 and row["kernel_ms"] > 0, phase
        assert sum(item["calls"] for item in row["top"]) <= row["kernels"]
    assert any(item["name"] == "gather_ar" for item in result["phases"]["bounce"]["top"])
    assert result["lc_kernels_of"] == "plan steps"
    assert result["NP"] > 0 and result["NL"] > 0


FAKE = {"backend": "reference", "device": "cpu", "case": "fast", "NP": 3, "NL": 7,
        "lc_kernels_of": "fast call",
        "phases": {"lc": {"wall_ms": 1.5, "kernel_ms": 1.25, "kernels": 2,
                          "top": [{"name": "oracle", "calls": 2, "ms": 1.25}]},
                   "bounce": {"wall_ms": float("nan"), "kernel_ms": 0.0, "kernels": 0,
                              "top": []}}}


def test_the_command_prints_the_tables_and_writes_the_json_once(tmp_path, monkeypatch):
    calls = []
    monkeypatch.setattr(profile_command, "profile",
                        lambda *args: calls.append(args) or FAKE)
    out = tmp_path / "profile.json"
    args = ["profile", "reference", "--case", "fast", "--out", str(out), "--reps", "2"]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    assert calls == [("reference", "cpu", "fast", 2)]
    assert "NP=3 NL=7 (lc kernels of the fast call)" in result.output
    assert "-- lc: wall 1.500 ms (fast call), kernels 1.250 ms in 2 launches" in result.output
    assert "1.250 ms     2x  oracle" in result.output
    assert "-- bounce: wall nan ms (fast call), no kernel times" in result.output
    written = json.loads(out.read_text())
    assert written["phases"]["bounce"]["wall_ms"] is None
    assert written["phases"]["lc"] == FAKE["phases"]["lc"]
    again = CliRunner().invoke(app, args)
    assert again.exit_code != 0 and "--force" in str(again.exception)
    assert len(calls) == 1  # refused before any work
    assert CliRunner().invoke(app, [*args, "--force"]).exit_code == 0


def test_an_unknown_case_is_refused_by_name():
    result = CliRunner().invoke(app, ["profile", "reference", "--case", "slow"])
    assert result.exit_code != 0 and "--case" in str(result.exception)
