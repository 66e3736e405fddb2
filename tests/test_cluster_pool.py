"""Pools of hosts on a cluster (``linkbench run --cluster ray --pool``): hosts with the same
devices share the points instead of each running all of them. The scheduler is checked alone;
the sweep on a local Ray cluster of two nodes (one CPU each), skipped by name without Ray."""

from __future__ import annotations

import json

import pytest
from typer.testing import CliRunner

from framework.cli.app import app
from framework.harness.cluster.placement import Slots
from framework.harness.results.directory import RunDirectory
from tests.test_cluster import _scenario

runner = CliRunner()


def test_jobs_go_to_the_least_busy_free_node_of_their_pool():
    slots = Slots({"a": ["n1", "n2"], "b": ["n1", "n2"], "c": ["n1", "n2"], "d": ["n2"]},
                  {"n1": 1, "n2": 1})
    assert slots.next_jobs() == [("a", "n1"), ("b", "n2")]  # c and d wait for a free node
    assert slots.next_jobs() == []
    slots.done("n2")
    assert slots.next_jobs() == [("c", "n2")]
    slots.done("n1")
    assert slots.next_jobs() == []  # d may run on n2 only, which is busy
    slots.done("n2")
    assert slots.next_jobs() == [("d", "n2")]


def test_a_job_lost_on_one_node_moves_to_another_of_its_pool_then_is_lost():
    slots = Slots({"a": ["n1", "n2"]}, {"n1": 2, "n2": 2})
    assert slots.next_jobs() == [("a", "n1")]
    slots.done("n1")
    assert slots.lost("a", "n1") is True
    assert slots.next_jobs() == [("a", "n2")]  # never back to the node that lost it
    slots.done("n2")
    assert slots.lost("a", "n2") is False and slots.next_jobs() == []


def test_a_node_runs_as_many_tasks_at_once_as_its_capacity():
    slots = Slots({job: ["gpu-node"] for job in "abc"}, {"gpu-node": 2})
    assert [node for _, node in slots.next_jobs()] == ["gpu-node", "gpu-node"]


@pytest.fixture(scope="module")
def two_nodes():
    """A local Ray cluster of two nodes with one CPU each (one machine, so one host name)."""
    ray = pytest.importorskip("ray", reason="Ray is not installed (pip install 'linkbench[ray]')")
    from ray.cluster_utils import Cluster

    cluster = Cluster(initialize_head=True, head_node_args={"num_cpus": 1})
    cluster.add_node(num_cpus=1)
    ray.init(address=cluster.address, log_to_driver=False)
    yield cluster
    ray.shutdown()
    cluster.shutdown()


@pytest.mark.slow
def test_a_pool_runs_each_point_once_and_records_where(tmp_path, two_nodes):
    scenario = _scenario(tmp_path)
    pooled = runner.invoke(app, ["run", str(scenario), "--out", str(tmp_path / "pool"),
                                 "--cluster", "ray", "--pool"])
    assert pooled.exit_code == 0, pooled.output
    assert "points shared by" in pooled.output
    files = sorted((tmp_path / "pool" / "points").glob("*.json"))
    assert [p.stem for p in files] == sorted(f"reference__cpu__{m}-n16-a1_{a}-p0"
                                             for m in ("ar", "iv") for a in (4, 16))
    manifest = RunDirectory(tmp_path / "pool").manifest()
    (pool, members), = manifest["pools"].items()
    assert len(members) == 2 and pool.endswith("+1") and list(manifest["hosts"]) == [pool]
    summaries = [json.loads(p.read_text())["summary"] for p in files]
    assert {s["host"] for s in summaries} == {pool}
    assert {s["ran_on"] for s in summaries} == {manifest["environment"]["host"]}
    each = runner.invoke(app, ["run", str(scenario), "--out", str(tmp_path / "each"),
                               "--cluster", "ray"])
    assert each.exit_code == 0, each.output
    assert len(RunDirectory(tmp_path / "each").point_files()) == 8  # every host, every point
