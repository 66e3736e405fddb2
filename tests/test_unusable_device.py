"""A device that is listed but cannot compile never breaks the job or the tests.

The OpenCL compiler is made to fail as PoCL's does on a CPU its LLVM does not know
(``tests.broken_opencl``). Then: ``linkbench backends`` lists the device ``unusable`` with the
cause; a sweep over ``all`` or a kind leaves it out, saying so once, and exits 0; asking for it
by name is one line and exit 2, for ``run`` as for ``render``; the test matrix makes it a skip
that names the cause; a build that fails in the middle of a run is one line in the point's
notes, the compiler's, not PyOpenCL's triple.
"""

from __future__ import annotations

import os
import subprocess
import sys

import pandas as pd
import pytest
from typer.testing import CliRunner

cl = pytest.importorskip("pyopencl")

from backends.opencl import OpenCLBackend
from backends.opencl.device import find_device
from backends.opencl.kernels.build_log import compiler_cause
from framework.cli.app import app
from framework.core import probe
from framework.core.errors import DeviceUnusableError
from framework.core.registry import resolve_devices
from tests import broken_opencl
from tests.broken_opencl import CAUSE
from tests.conftest import ROOT, backend_device_params
from tests.devices import usable
from tests.test_sweep_exit import _linkbench
from tests.test_output_paths import PAIR

if not OpenCLBackend.devices():
    pytest.skip("no OpenCL device present to break", allow_module_level=True)
DEVICE = OpenCLBackend.devices()[0].name
LABEL = DEVICE  # an OpenCL device's name starts with its backend's: opencl:pocl


@pytest.fixture
def broken(monkeypatch):
    """Every OpenCL build fails for this test; the probes' verdicts are dropped before and
    after, so no other test sees this one's."""
    broken_opencl.install(monkeypatch)
    yield
    probe.forget()


def _scenario(tmp_path, device: str = "cpu"):
    scene = tmp_path / "pair.yaml"
    scene.write_text(PAIR)
    path = tmp_path / "sweep.yaml"
    path.write_text(f"name: sweep\nscene: {scene}\naxes: {{bins: [16], a_min: [1/4], "
                    f"method: [ar], backend: [all], device: [{device}]}}\n"
                    "measure: {modes: [staged], warmup: 0, repeats: 1}\n")
    return path


def test_the_cause_is_the_compilers_first_line_not_pyopencls_wrapping():
    platform = "Portable Computing Language"
    assert compiler_cause(broken_opencl.MESSAGE, platform) == CAUSE
    undeclared = broken_opencl.MESSAGE.replace(
        "error: unknown target CPU 'generic'", "error: k.cl:1:38: use of undeclared identifier 'x'")
    assert compiler_cause(undeclared, platform) == "error: k.cl:1:38: use of undeclared identifier 'x'"


def test_a_real_compile_error_is_reported_by_its_log_line():
    context = cl.Context([cl.get_platforms()[0].get_devices()[0]])
    with pytest.raises(cl.RuntimeError) as info:
        cl.Program(context, "kernel void k(global int *a) { a[0] = undeclared_name; }").build()
    cause = compiler_cause(str(info.value), context.devices[0].platform.name)
    assert "undeclared_name" in cause and "BUILD_PROGRAM_FAILURE" not in cause, cause


def test_the_probe_fails_once_per_process_with_the_cause(broken, monkeypatch):
    builds = []

    def counted(self, *args, **kwargs):
        builds.append(1)
        broken_opencl.failing_build(self, *args, **kwargs)
    monkeypatch.setattr(cl.Program, "build", counted)
    assert probe.failure(OpenCLBackend, DEVICE) == CAUSE
    assert probe.failure(OpenCLBackend, DEVICE) == CAUSE
    assert builds == [1]


def test_a_working_device_passes_its_probe():
    probe.forget()
    assert probe.failure(OpenCLBackend, DEVICE) is None
    assert DEVICE in usable(OpenCLBackend)


def test_backends_lists_the_device_unusable_with_the_cause(broken):
    output = CliRunner().invoke(app, ["backends"], env={"COLUMNS": "250"}).output
    row = next(line for line in output.splitlines() if DEVICE in line)
    assert "unusable" in row and CAUSE in row and " ok " not in row, output


def test_the_matrix_makes_the_device_a_skip_that_names_the_cause(broken):
    params = {param.id: param for param in backend_device_params()}
    param = params[f"opencl-{DEVICE}"]
    reasons = [mark.kwargs["reason"] for mark in param.marks if mark.name == "skip"]
    assert reasons == [f"{LABEL} cannot be used: {CAUSE}"]
    others = [p for key, p in params.items() if key.startswith("reference-")]
    assert others and not any(p.marks for p in others)


def test_resolving_the_device_by_name_or_backend_is_one_error_line(broken):
    for wanted in ("all", DEVICE, "cpu"):
        with pytest.raises(DeviceUnusableError) as info:
            resolve_devices(OpenCLBackend, wanted)
        assert str(info.value) == f"{LABEL} cannot be used: {CAUSE}"


def test_a_sweep_over_cpu_devices_leaves_it_out_once_and_exits_0(broken, tmp_path, monkeypatch,
                                                                  capsys):
    out = tmp_path / "run"
    assert _linkbench(monkeypatch, "run", str(_scenario(tmp_path)), "--out", str(out)) == 0
    printed = capsys.readouterr()
    text = printed.out + printed.err
    assert text.count(f"left out {LABEL}: {CAUSE}") == 1, text
    assert "BUILD_PROGRAM_FAILURE" not in text
    summary = pd.read_csv(out / "summary.csv")
    assert "opencl" not in set(summary["backend"]) and "reference" in set(summary["backend"])


@pytest.mark.parametrize("option", ["--backend", "--device"])
def test_asking_for_it_by_name_is_one_line_and_exit_2(broken, tmp_path, monkeypatch, capsys,
                                                     option):
    value = "opencl" if option == "--backend" else DEVICE
    out = tmp_path / "run"
    assert _linkbench(monkeypatch, "run", str(_scenario(tmp_path)), option, value, "--out",
                      str(out)) == 2
    error = capsys.readouterr().err.strip()
    assert error == f"error: {LABEL} cannot be used: {CAUSE}"
    assert not out.exists()


def test_a_build_that_fails_during_a_run_is_the_compilers_line_once(tmp_path, monkeypatch,
                                                                     capsys):
    probe.forget()
    assert probe.failure(OpenCLBackend, DEVICE) is None  # the probe passed; the run's build fails
    broken_opencl.install(monkeypatch)
    monkeypatch.setattr(probe, "_VERDICTS", {(OpenCLBackend, DEVICE): None})
    out = tmp_path / "run"
    assert _linkbench(monkeypatch, "run", str(_scenario(tmp_path, DEVICE)), "--backend",
                      "opencl", "--out", str(out)) == 1
    text = " ".join(capsys.readouterr().out.split())  # the console wraps long lines
    assert text.count(": error: ") == 1 and "BUILD_PROGRAM_FAILURE" not in text, text
    assert ": error: DeviceUnusableError: OpenCL program 'links' does not build" in text
    assert text.count(CAUSE) == 1, text
    notes = pd.read_csv(out / "summary.csv")["notes"][0]
    assert notes.splitlines()[0] == ("DeviceUnusableError: OpenCL program 'links' does not build "
                                     f"for {find_device(DEVICE).device.name.strip()}: "
                                     f"{CAUSE}")
    probe.forget()


def _broken_linkbench(tmp_path, *args: str) -> subprocess.CompletedProcess:
    """``linkbench ARGS`` in a new interpreter whose OpenCL builds all fail (a sitecustomize
    installs ``tests.broken_opencl`` before anything runs)."""
    site = tmp_path / "site"
    site.mkdir(exist_ok=True)
    (site / "sitecustomize.py").write_text(broken_opencl.SITECUSTOMIZE)
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(site), str(ROOT)]),
           "COLUMNS": "250"}
    return subprocess.run([sys.executable, "-m", "framework", *args], capture_output=True,
                          text=True, cwd=tmp_path, env=env, timeout=300, check=False)


@pytest.mark.slow
def test_the_commands_in_a_process_whose_compiler_fails(tmp_path):
    listing = _broken_linkbench(tmp_path, "backends")
    assert listing.returncode == 0, listing.stderr
    row = next(line for line in listing.stdout.splitlines() if DEVICE in line)
    assert "unusable" in row and CAUSE in row, listing.stdout
    render = _broken_linkbench(tmp_path, "render", "cornell_box", "--method", "ar", "--bins",
                               "16", "--amin", "1/4", "--bounces", "1", "--backend", "opencl",
                               "--out", str(tmp_path / "box.png"))
    assert render.returncode == 2, render.stderr
    assert render.stderr.strip() == f"error: {LABEL} cannot be used: {CAUSE}", render.stderr
    assert "Traceback" not in render.stderr and not (tmp_path / "box.png").exists()


@pytest.mark.slow
def test_the_opencl_tests_skip_with_the_cause_where_the_compiler_fails(tmp_path):
    site = tmp_path / "site"
    site.mkdir()
    (site / "sitecustomize.py").write_text(broken_opencl.SITECUSTOMIZE)
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(site), str(ROOT)])}
    done = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-rs",
                           "tests/test_opencl_scan.py", "tests/test_opencl_recording.py",
                           "tests/test_conformance.py", "-k", "opencl"],
                          capture_output=True, text=True, cwd=ROOT, env=env, timeout=600,
                          check=False)
    assert done.returncode == 0, done.stdout[-3000:]
    assert "failed" not in done.stdout.splitlines()[-1] and CAUSE in done.stdout, done.stdout[-3000:]


def test_a_cluster_host_survey_names_the_devices_it_leaves_out(broken, tmp_path):
    """On a cluster each host probes its own devices: its survey (what its worker reports to
    the driver, which prints one line per host and device) names the rejected one."""
    from framework.harness.cluster.task import survey
    from framework.harness.sweep.scenario import load_scenario

    found = survey(load_scenario(_scenario(tmp_path)), None, None, "node-1")
    assert found.left_out == {LABEL: CAUSE}
    assert found.jobs and all(job.target.backend != "opencl" for job in found.jobs)
