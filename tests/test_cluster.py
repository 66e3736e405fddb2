"""Sweeps on a local Ray of 2 CPUs (``linkbench run --cluster ray``): the same points, counts and
gates as a local run (the whole smoke scenario, every installed backend); a worker lost
mid-point is retried and nothing is lost; a point lost after its retries is left for
``--resume``. Skipped, by name, where Ray is not installed."""

from __future__ import annotations

import json

import pytest
from typer.testing import CliRunner

from framework.cli.app import app
from framework.cli.commands.run import FAILED, INTERRUPTED
from framework.harness.cluster.task import FAULT_VARIABLE
from framework.harness.results.directory import RunDirectory
from tests.test_sweep_exit import _scenario as sweep_scenario

runner = CliRunner()
# What must agree between a local and a cluster run, point by point.
COMPARED = ("status", "NP", "NL", "NL_before_reduction", "MB", "rounds", "tree_size",
            "queue_lengths", "mismatched_links", "gates", "host")


@pytest.fixture(scope="module")
def fault_file(tmp_path_factory):
    """A local Ray of 2 CPUs, started once; its workers read the fault hook's file, returned."""
    ray = pytest.importorskip("ray", reason="Ray is not installed (pip install 'linkbench[ray]')")
    path = tmp_path_factory.mktemp("fault") / "fault.json"
    patch = pytest.MonkeyPatch()
    patch.setenv(FAULT_VARIABLE, str(path))  # before ray.init: its workers inherit it
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield path
    ray.shutdown()
    patch.undo()


def _scenario(tmp_path):
    """Four points of the reference (ar and iv, A_min 1/4 and 1/16) on a three-face scene."""
    return sweep_scenario(tmp_path, a_min="[1/4, 1/16]")


def _run(*args):
    return runner.invoke(app, ["run", *map(str, args)])


def _summaries(out) -> dict[str, dict]:
    return {p.stem: json.loads(p.read_text())["summary"]
            for p in sorted((out / "points").glob("*.json"))}


@pytest.mark.slow
def test_a_local_ray_run_of_smoke_has_the_local_runs_points_counts_and_gates(tmp_path,
                                                                           fault_file):
    local, cluster = tmp_path / "local", tmp_path / "cluster"
    assert _run("smoke", "--out", local).exit_code == 0
    result = _run("smoke", "--out", cluster, "--cluster", "ray", "--address", "local")
    assert result.exit_code == 0, result.output
    a, b = _summaries(local), _summaries(cluster)
    assert sorted(a) == sorted(b) and len(a) == 4 * len({s["backend"] for s in a.values()})
    for ident in a:
        assert {k: a[ident][k] for k in COMPARED} == {k: b[ident][k] for k in COMPARED}, ident
    gated = [s for s in b.values() if s["backend"] != "reference"]
    assert gated and all(s["gates"] and s["status"] == "ok" for s in gated)
    manifest = RunDirectory(cluster).manifest()
    assert list(manifest["hosts"]) == [manifest["environment"]["host"]]


@pytest.mark.slow
def test_a_worker_killed_mid_point_is_retried_and_the_sweep_completes(tmp_path, fault_file):
    ident = "reference__cpu__iv-n16-a1_4-p0"
    fault_file.write_text(json.dumps({"point": ident, "crashes": 1}))
    out = tmp_path / "run"
    result = _run(_scenario(tmp_path), "--out", out, "--cluster", "ray", "--retries", "1")
    assert result.exit_code == 0, result.output
    assert json.loads(fault_file.read_text())["crashes"] == 0  # the worker did die once
    written = {p.summary["point"]: p.summary["status"] for p in RunDirectory(out).point_files()}
    assert written == {f"{m}-n16-a1_{a}-p0": "ok" for m in ("ar", "iv") for a in (4, 16)}


@pytest.mark.slow
def test_a_point_lost_after_its_retries_is_left_for_resume(tmp_path, fault_file):
    ident = "reference__cpu__ar-n16-a1_16-p0"
    fault_file.write_text(json.dumps({"point": ident, "crashes": 2}))
    out, scenario = tmp_path / "run", _scenario(tmp_path)
    result = _run(scenario, "--out", out, "--cluster", "ray", "--retries", "1")
    assert result.exit_code == FAILED, result.output
    assert "1 points lost after 1 retries" in result.output and "--resume" in result.output
    assert "reference:cpu ar-n16-a1_16-p0" in result.output
    assert sorted(p.stem for p in (out / "points").glob("*.json")) == sorted(
        f"reference__cpu__{m}-n16-a1_{a}-p0" for m, a in (("ar", 4), ("iv", 4), ("iv", 16)))
    again = _run(scenario, "--out", out, "--resume")  # locally: the same point names
    assert again.exit_code == 0, again.output
    assert "3 of 4 points done" in again.output
    assert len(RunDirectory(out).point_files()) == 4


def test_a_scenario_error_found_on_a_worker_is_one_clear_line(tmp_path, fault_file):
    result = _run(_scenario(tmp_path), "--out", tmp_path / "run", "--cluster", "ray",
                  "--backend", "nonesuch")
    assert result.exit_code != 0
    assert "unknown backend 'nonesuch'" in str(result.exception)
    assert not (tmp_path / "run").exists()


def test_tasks_hold_their_device_alone_on_their_node(fault_file):
    import ray

    from framework.core.config import LinkConfig
    from framework.core.stages import DeviceInfo
    from framework.harness.cluster.driver import Node, task_options
    from framework.harness.sweep.runner import Job, Target
    from framework.harness.sweep.scenario import Point

    node = Node("ab" * 28, "gpu-a", 16.0, 2.0)
    point = Point(LinkConfig(16, 1 / 4, "ar", 0), "warp", "all")
    gpu = task_options(ray, Job(point, Target("warp", DeviceInfo("cuda:0", "gpu"))), node, 3)
    cpu = task_options(ray, Job(point, Target("warp", DeviceInfo("cpu", "cpu"))), node, 3)
    assert (gpu["num_gpus"], gpu["num_cpus"]) == (1, 1)
    assert (cpu["num_gpus"], cpu["num_cpus"]) == (0, 16.0)
    assert gpu["max_retries"] == 3 and gpu["retry_exceptions"] is False
    assert gpu["scheduling_strategy"].node_id == node.node_id
    assert gpu["scheduling_strategy"].soft is False


@pytest.mark.slow
def test_ctrl_c_on_the_driver_cancels_the_tasks_and_keeps_what_finished(tmp_path, fault_file,
                                                                        monkeypatch):
    from framework.cli.commands import run as run_command
    fault_file.unlink(missing_ok=True)
    original, calls = run_command._Bar.finished, []

    def interrupted(self, job, summary):
        if calls:
            raise KeyboardInterrupt
        calls.append(job)
        original(self, job, summary)

    monkeypatch.setattr(run_command._Bar, "finished", interrupted)
    out = tmp_path / "run"
    result = _run(_scenario(tmp_path), "--out", out, "--cluster", "ray")
    assert result.exit_code == INTERRUPTED, result.output
    # the second point was written as it arrived, then Ctrl-C: the other two are cancelled
    assert "interrupted: 2 of 4 points written" in result.output and "--resume" in result.output
    assert len(RunDirectory(out).point_files()) == 2 and (out / "summary.csv").exists()
