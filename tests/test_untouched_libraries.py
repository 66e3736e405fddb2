"""A run on one backend imports no other backend's library (nor matplotlib, which draws no
chart there), so none of them initialises or writes its cache; the manifest records the
backends the run used."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from tests.conftest import ROOT

LIBRARIES = ("warp", "pyopencl", "torch", "triton", "matplotlib", "ray", "plotly")

SCRIPT = """
import sys
from framework.cli.app import app
try:
    app(["run", "smoke", "--backend", "reference", "--out", sys.argv[1]])
except SystemExit as exit:
    assert exit.code in (0, None), exit.code
print("imported:", *(m for m in {libraries!r} if m in sys.modules))
"""


@pytest.mark.slow
def test_a_reference_run_imports_no_other_backend_library(tmp_path):
    out = tmp_path / "run"
    done = subprocess.run([sys.executable, "-c", SCRIPT.format(libraries=LIBRARIES), str(out)],
                          cwd=ROOT, capture_output=True, text=True, timeout=600,
                          env={"PYTHONPATH": str(ROOT), "HOME": str(tmp_path),
                               "PATH": "/usr/bin:/bin", "LINKBENCH_CACHE": "off"})
    assert done.returncode == 0, done.stderr[-2000:]
    [line] = [line for line in done.stdout.splitlines() if line.startswith("imported:")]
    assert line == "imported:", line
    manifest = json.loads((out / "manifest.json").read_text())
    assert sorted(manifest["environment"]["backends"]) == ["reference"]
