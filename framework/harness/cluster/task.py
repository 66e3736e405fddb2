"""What a cluster's worker runs (``harness.cluster.driver`` submits it): the survey of one host and
the measurement of one job. Nothing here imports Ray; the driver wraps these functions.

A point's worker holds its device alone (``num_gpus=1``: Ray sets ``CUDA_VISIBLE_DEVICES``, so
the device is ``cuda:0``; a CPU point holds every CPU of its node), and measures with the same
``Sweep.measure_job`` as a local run.
"""

from __future__ import annotations

import json
import os
import platform
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from framework.core.errors import BackendUnavailableError
from framework.harness.measure.environment import environment
from framework.harness.results.directory import write_atomic
from framework.harness.sweep.runner import (Job, PointRecord, Sweep, left_out, planned_points,
                                             sweep_jobs, unavailable_backends)
from framework.harness.sweep.scenario import Scenario

# Test hook: names a JSON file {"point": ident, "crashes": n}; a worker about to measure that
# point ends its process (as a lost worker would) while n > 0, counting n down.
FAULT_VARIABLE = "LINKBENCH_CLUSTER_FAULT"

_SWEEPS: dict[str, Sweep] = {}  # run id -> this worker's Sweep (its backends stay built)


@dataclass(frozen=True)
class HostSurvey:
    """One host as its own worker sees it.

    Attributes:
        host: the host's name (``platform.node()``); node_id: its Ray node.
        environment: its ``harness.measure.environment.environment()``.
        jobs: the jobs of the scenario there (``runner.plan`` on the host's own backends and
            devices; a GPU is ``cuda:0``, the one a point's worker is given).
        unavailable: backends that failed to load there, with the reason.
        error: why no job matches there (None where some do).
        left_out: devices present there that failed their probe (``runner.left_out``):
            ``backend:device`` -> the cause in one line.
    """

    host: str
    node_id: str
    environment: dict[str, Any]
    jobs: list[Job] = field(default_factory=list)
    unavailable: dict[str, str] = field(default_factory=dict)
    error: str | None = None
    left_out: dict[str, str] = field(default_factory=dict)


def survey(scenario: Scenario, backends: list[str] | None, devices: list[str] | None,
           node_id: str) -> HostSurvey:
    """Surveys this host: its environment and the scenario's jobs on its devices."""
    host = platform.node()
    rejected = left_out(planned_points(scenario, backends, devices))
    try:
        jobs = sweep_jobs(scenario, backends, devices)
    except BackendUnavailableError as error:  # this host has no matching device; others may
        return HostSurvey(host, node_id, environment(), [], unavailable_backends(), str(error),
                          rejected)
    return HostSurvey(host, node_id, environment(), jobs, unavailable_backends(),
                      left_out=rejected)


def measure(scenario: Scenario, run_id: str, job: Job) -> PointRecord:
    """Measures ``job`` on this worker's device (``Sweep.measure_job``)."""
    _fault(job.ident)
    if run_id not in _SWEEPS:
        _SWEEPS[run_id] = Sweep(scenario, None, run_id)
    return _SWEEPS[run_id].measure_job(job)


def _fault(ident: str) -> None:
    """The test hook of FAULT_VARIABLE: ends the process before measuring the named point."""
    path = os.environ.get(FAULT_VARIABLE)
    if not path or not Path(path).is_file():
        return
    fault = json.loads(Path(path).read_text())
    if fault.get("point") != ident or fault.get("crashes", 0) <= 0:
        return
    write_atomic(Path(path), json.dumps({**fault, "crashes": fault["crashes"] - 1}))
    os._exit(1)
