"""A backend on a device is labelled ``backend:device`` once, everywhere a report names it:
``opencl:pocl``, never ``opencl:opencl:pocl`` (an OpenCL device's name starts with its
backend's)."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import pandas as pd
import pytest

from framework.core.stages import key_label, target_label
from framework.report.compare_context import context_differences
from framework.report.load import Measurements, _clock_state
from framework.report.formats import header_lines

OPENCL = ("opencl", "opencl:pocl")


@pytest.mark.parametrize("key, label", [
    ("opencl:opencl:pocl", "opencl:pocl"), ("opencl:opencl:nvidia:1", "opencl:nvidia:1"),
    ("warp:cuda:0", "warp:cuda:0"), ("reference:cpu", "reference:cpu"),
    ("opencl:opencl:pocl@node-2", "opencl:pocl@node-2"), ("torch:cpu@node-2", "torch:cpu@node-2")])
def test_a_key_is_labelled_once(key, label):
    assert key_label(key) == label


def test_target_label_names_the_backend_once():
    assert target_label(*OPENCL) == "opencl:pocl"
    assert target_label("warp", "cuda:0") == "warp:cuda:0"


def _measurements(status: str = "mismatch") -> Measurements:
    summaries = pd.DataFrame([{"point": "ar-n16", "backend": OPENCL[0], "device": OPENCL[1],
                               "status": status, "notes": "links differ", "throttled": True}])
    meta = {"run_id": "r", "kind": "run directory", "date": "d", "machine": "m", "devices": "-",
            "versions": "-", "commit": "-", "command": "c", "measure": "{}"}
    return Measurements(source=Path("r"), meta=meta, rows=pd.DataFrame(), summaries=summaries)


def test_the_report_header_labels_failed_and_throttled_points_once():
    lines = header_lines(_measurements())
    text = "\n".join(lines)
    assert "Failed: opencl:pocl ar-n16: mismatch links differ" in text
    assert "Throttled: opencl:pocl ar-n16" in text
    assert "opencl:opencl" not in text


def test_the_device_state_line_labels_each_target_once():
    line = _clock_state({"opencl:opencl:pocl": {"before": {"cpu": {"governor": "x"}}}})
    assert line.startswith("opencl:pocl: ") and "opencl:opencl" not in line


def test_compare_names_a_differing_card_once():
    a = SimpleNamespace(context={"cards": {"opencl:opencl:pocl": "one CPU"}})
    b = SimpleNamespace(context={"cards": {"opencl:opencl:pocl": "another CPU"}})
    lines, _ = context_differences(a, b)
    assert lines == ["card of opencl:pocl: 'one CPU' in A, 'another CPU' in B"]
