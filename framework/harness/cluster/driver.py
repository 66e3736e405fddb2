"""Sweeps on a Ray cluster: one Ray task per point x backend x device, written by the driver.

The driver may have no GPU, so devices are found on the workers: a survey task per node
(``cluster_task.survey``; on a GPU node with ``num_gpus=1``, so that it sees what a point's
worker will see) plans the scenario there. Every host runs every point it has a device for;
where the cluster has several hosts, a point's name starts with its host's. Each point is then a
task pinned to its node (``NodeAffinitySchedulingStrategy``) that holds its device alone: one
GPU (``num_gpus=1``, and one CPU), or every CPU of the node for a CPU device, so CPU points run
one at a time per node and never beside a GPU point's host work.

With ``pool`` (``--pool``), hosts with the same devices form one pool that shares the points:
each point runs once, on whichever node of its pool is free (``cluster_schedule.Slots``), and
the run names the pool (its first host, ``+N`` for the others) where a local run names nothing;
each point records the host that ran it (``ran_on``).

A worker or node lost mid-point is Ray's to retry (``max_retries``); an exception of the task is
not retried but recorded as an ``error`` point, as a local run records it. A point still lost
after its retries moves to another node of its pool, or is left unwritten, for ``--resume``.
Ray is imported inside functions only: without it, nothing else changes.
"""

from __future__ import annotations

import logging
import os
import socket
from contextlib import contextmanager
from dataclasses import dataclass, replace
from typing import Any, Callable, Iterator

from framework.core.errors import BackendUnavailableError, ConfigError, LinkbenchError
from framework.core.stages import target_label
from framework.harness.cluster import task as cluster_task
from framework.harness.cluster.placement import Slots
from framework.harness.sweep.runner import Job, PointRecord, Sweep
from framework.harness.sweep.scenario import Scenario

RETRIES = 2  # the default of --retries: runs of a point after its worker or node was lost
LOCAL = "local"  # --address local: start a Ray instance on this machine
PROBE_S = 5.0  # how long the head of --address has to answer
INSTALL = "Ray installed: pip install 'linkbench[ray]'"


@dataclass(frozen=True)
class Node:
    """One alive Ray node: its id, host name and CPU and GPU counts."""

    node_id: str
    host: str
    cpus: float
    gpus: float


@dataclass
class ClusterPlan:
    """The jobs of a sweep over a cluster, and where each runs.

    Attributes:
        jobs: every job on every host or pool (``Job.host`` set where there are several).
        nodes: job identifier -> the nodes that may run it (its host's; its pool's).
        hosts: ``{"environment": {host or pool: environment}, "unavailable": {backend:
            reason}}``, and with pools ``"pools": {pool: {host: environment}}``
            (``runner.start_or_resume``'s ``hosts``).
        messages: one line per host or pool: its jobs, or why it has none.
    """

    jobs: list[Job]
    nodes: dict[str, list[Node]]
    hosts: dict[str, Any]
    messages: list[str]


def import_ray() -> Any:
    """The ``ray`` module.

    Raises:
        ConfigError: Ray is not installed, saying how to install it.
    """
    try:
        import ray
    except ImportError:
        raise ConfigError("command line", "--cluster", "ray", INSTALL) from None
    return ray


@contextmanager
def connected(address: str | None) -> Iterator[Any]:
    """Ray, connected to the cluster at ``address`` (default ``RAY_ADDRESS``; ``local``
    starts one on this machine) and disconnected afterwards; a Ray already initialised in
    this process is used as it is.

    Raises:
        ConfigError: Ray absent, no address, or no cluster at the address.
    """
    ray = import_ray()
    if ray.is_initialized():
        yield ray
        return
    address = address or os.environ.get("RAY_ADDRESS")
    if not address:
        raise ConfigError("command line", "--address", None, "a Ray cluster's address (or "
                          "RAY_ADDRESS set), or 'local' to start one on this machine")
    local = {"address": "local", "include_dashboard": False} if address == LOCAL else {}
    if not local:
        _check_reachable(address)
    try:
        ray.init(**(local or {"address": address}), log_to_driver=False,
                 logging_level=logging.WARNING)  # the progress bar, not Ray's start-up lines
    except (ConnectionError, RuntimeError, ValueError) as error:
        raise ConfigError("command line", "--address", address, "a running Ray cluster "
                          f"(ray start --head); {type(error).__name__}: "
                          f"{str(error).splitlines()[0] if str(error) else ''}") from None
    try:
        yield ray
    finally:
        ray.shutdown()


def _check_reachable(address: str) -> None:
    """Refuses an address whose head does not answer within PROBE_S seconds (Ray itself waits
    minutes); ``auto`` and addresses without a port are left to Ray.

    Raises:
        ConfigError: naming the address and the error.
    """
    host, _, port = address.split("://")[-1].rpartition(":")
    if not host or not port.isdigit():
        return
    try:
        socket.create_connection((host, int(port)), timeout=PROBE_S).close()
    except OSError as error:
        raise ConfigError("command line", "--address", address, "a running Ray cluster's head "
                          f"(ray start --head); {type(error).__name__}: {error}") from None


def alive_nodes(ray: Any) -> list[Node]:
    """The cluster's alive nodes, in a stable order (by host, then id)."""
    nodes = [Node(n["NodeID"], n.get("NodeManagerHostname") or n["NodeID"][:8],
                  float(n["Resources"].get("CPU", 0)), float(n["Resources"].get("GPU", 0)))
             for n in ray.nodes() if n.get("Alive")]
    return sorted(nodes, key=lambda n: (n.host, n.node_id))


def _pinned(ray: Any, node: Node) -> dict[str, Any]:
    from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy
    return {"scheduling_strategy": NodeAffinitySchedulingStrategy(node.node_id, soft=False)}


def _got(ray: Any, refs: list) -> list:
    """``ray.get(refs)``, raising a task's own linkbench error as it is (a bad scenario)."""
    try:
        return ray.get(refs)
    except ray.exceptions.RayTaskError as error:
        if isinstance(error.cause, LinkbenchError):
            raise error.cause from None
        raise


def survey_cluster(ray: Any, scenario: Scenario, backends: list[str] | None,
                   devices: list[str] | None, pool: bool = False) -> ClusterPlan:
    """Surveys every node and plans the sweep's jobs on each host, or once per pool.

    Raises:
        BackendUnavailableError: no node, or no job on any node (each host's reason named).
        ConfigError, UnknownBackendError: the scenario or a selector is wrong.
    """
    nodes = alive_nodes(ray)
    if not nodes:
        raise BackendUnavailableError("the Ray cluster has no alive node")
    remote = ray.remote(cluster_task.survey)
    refs = [remote.options(num_cpus=0, num_gpus=1 if node.gpus >= 1 else 0,
                           **_pinned(ray, node)).remote(scenario, backends, devices, node.node_id)
            for node in nodes]
    surveys = dict(zip(_host_names(nodes), _got(ray, refs)))
    by_id = {node.node_id: node for node in nodes}
    groups = _pools(surveys) if pool else {name: [name] for name in surveys}
    several = len(groups) > 1
    jobs, where, messages = [], {}, []
    for group, members in groups.items():
        found = surveys[members[0]]
        mine = [replace(job, host=group) if several else job for job in found.jobs]
        jobs += mine
        where.update({job.ident: [by_id[surveys[m].node_id] for m in members] for job in mine})
        shared = f" shared by {', '.join(members)}" if pool else ""
        messages.append(f"{'pool' if pool else 'host'} {group}: {len(mine)} points{shared}"
                        if mine else f"host {group}: no points ({found.error})")
        messages += [f"host {m}: left out {label}: {cause}" for m in members
                     for label, cause in surveys[m].left_out.items()]
    if not jobs:
        raise BackendUnavailableError(f"{scenario.source}: no host of the cluster has a "
                                      f"matching backend and device: {'; '.join(messages)}")
    return ClusterPlan(jobs, where, _hosts(surveys, groups, several, pool), messages)


def _pools(surveys: dict[str, Any]) -> dict[str, list[str]]:
    """Hosts with the same devices (backend, device name and description of every job), as
    ``{pool name: [host, ...]}``; a pool is named for its first host, ``+N`` for the others."""
    signatures: dict[tuple, list[str]] = {}
    for name, found in surveys.items():
        key = tuple(sorted({(j.target.backend, j.target.device.name,
                             j.target.device.description) for j in found.jobs}))
        signatures.setdefault(key, []).append(name)
    return {(members[0] + (f"+{len(members) - 1}" if len(members) > 1 else "")): members
            for members in signatures.values()}


def _hosts(surveys: dict[str, Any], groups: dict[str, list[str]], several: bool,
           pool: bool) -> dict[str, Any]:
    """The manifest's view of the hosts: one environment per host (per pool, its first
    host's, with every member's under ``pools``) and the backends unavailable there."""
    unavailable = {(f"{b}@{group}" if several else b): reason
                   for group, members in groups.items()
                   for b, reason in surveys[members[0]].unavailable.items()}
    hosts = {"environment": {group: surveys[members[0]].environment
                             for group, members in groups.items()},
             "unavailable": unavailable}
    if pool:
        hosts["pools"] = {group: {m: surveys[m].environment for m in members}
                          for group, members in groups.items()}
    return hosts


def _host_names(nodes: list[Node]) -> list[str]:
    """One name per node: its host's, with ``-2``, ``-3`` ... for further nodes of one host."""
    names, seen = [], {}
    for node in nodes:
        seen[node.host] = seen.get(node.host, 0) + 1
        names.append(node.host if seen[node.host] == 1 else f"{node.host}-{seen[node.host]}")
    return names


def task_options(ray: Any, job: Job, node: Node, retries: int) -> dict[str, Any]:
    """How a job's task is scheduled: pinned to its node, holding its device alone, retried
    ``retries`` times when its worker or node is lost, never for an exception of its own."""
    gpu = job.target.device.kind == "gpu"
    return {"num_gpus": 1 if gpu else 0, "num_cpus": 1 if gpu else max(node.cpus, 1),
            "max_retries": retries, "retry_exceptions": False, **_pinned(ray, node)}


def dispatch(ray: Any, cluster: ClusterPlan, sweep: Sweep, todo: list[Job], retries: int,
             finished: Callable[[Job, dict[str, Any]], None]) -> list[str]:
    """Runs ``todo`` as tasks, at most a node's capacity at once on each (``Slots``), and
    writes each point as it arrives (``sweep.write``), calling ``finished(job, summary)`` after
    each. Ctrl-C cancels the tasks still running and keeps what was written.

    Returns:
        One line per point lost after its retries on every node that may run it (left
        unwritten, for ``--resume``).
    """
    remote = ray.remote(cluster_task.measure)
    scenario = ray.put(sweep.scenario)
    nodes = {n.node_id: n for job in todo for n in cluster.nodes[job.ident]}
    slots = Slots({job: [n.node_id for n in cluster.nodes[job.ident]] for job in todo},
                  {node_id: max(1, int(n.gpus)) for node_id, n in nodes.items()})
    pending: dict[Any, tuple[Job, Node]] = {}
    lost = []
    try:
        while True:
            for job, node_id in slots.next_jobs():
                node = nodes[node_id]
                ref = remote.options(**task_options(ray, job, node, retries)).remote(
                    scenario, sweep.run_id, job)
                pending[ref] = (job, node)
            if not pending:
                return lost
            ready, _ = ray.wait(list(pending), num_returns=1)
            job, node = pending.pop(ready[0])
            slots.done(node.node_id)
            record = _collect(ray, ready[0], job, sweep, node)
            if isinstance(record, str):
                if not slots.lost(job, node.node_id):
                    lost.append(record)
            else:
                finished(job, sweep.write(_named(record, job, node, cluster)))
    except KeyboardInterrupt:
        for ref in pending:
            ray.cancel(ref, force=True)
        raise


def _named(record: PointRecord, job: Job, node: Node, cluster: ClusterPlan) -> PointRecord:
    """A record names the run's label of where it ran as ``host`` (a pool's name; with several
    hosts, the host's, ``-2`` ... for further nodes of one machine) and the machine that
    measured it as ``ran_on``; a single host's record is as its worker wrote it."""
    if "pools" in cluster.hosts:
        label = job.host or next(iter(cluster.hosts["environment"]))
    elif job.host is not None:
        label = job.host
    else:
        return record
    ran_on = record.summary.get("host")
    return replace(record, summary={**record.summary, "host": label, "ran_on": ran_on},
                   rows=[{**row, "host": label} for row in record.rows])


def _collect(ray: Any, ref: Any, job: Job, sweep: Sweep, node: Node) -> PointRecord | str:
    """A finished task's record; an ``error`` record where the task raised; a line naming the
    point where its worker or node was lost after its retries."""
    try:
        return ray.get(ref)
    except ray.exceptions.RayTaskError as error:  # raised outside the measurement's own catch
        cause = error.cause if isinstance(error.cause, BaseException) else error
        record = sweep.failed(job, cause, trace=str(error).splitlines()[-1])
        return replace(record, summary={**record.summary, "host": node.host},
                       state={"before": None, "after": None})
    except ray.exceptions.RayError as error:  # the worker or node is gone, retries spent
        first = str(error).splitlines()[0] if str(error) else ""
        return (f"{target_label(job.target.backend, job.target.device.name)} "
                f"{job.point.key} on {node.host} ({type(error).__name__}: {first})")
