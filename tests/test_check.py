"""``linkbench check``: the conformance gate of one backend without a clone: it passes the
reference, fails a backend whose results are wrong or that raises, and refuses one that lacks
stages."""

from __future__ import annotations

import dataclasses

import pytest
from typer.testing import CliRunner

from backends.reference import ReferenceBackend
from framework.cli.app import app
from framework.core.config import LinkConfig
from framework.core.errors import LinkbenchError
from framework.core.registry import BackendEntry, missing_stages
from framework.core.stages import Backend
from framework.harness.gate import check

CONFIG = LinkConfig(16, 1 / 16, "ar")


class _WrongWeights(ReferenceBackend):
    """Recoded weights off by 1 %: a real error the gate must see."""

    def recode_links(self, scene, tree, links, bins):
        recoded = super().recode_links(scene, tree, links, bins)
        return dataclasses.replace(recoded, weight=recoded.weight * 1.01)


class _Raises(ReferenceBackend):
    def oracle(self, scene, queue):
        raise RuntimeError("clBuildProgram failed: BUILD_PROGRAM_FAILURE\n(30 lines of log)")


class _Incomplete(Backend):
    name = "incomplete"

    @classmethod
    def devices(cls):
        return []


def test_the_reference_passes_its_own_gate():
    row = check.check_case(ReferenceBackend("cpu"), "cornell_box", CONFIG, "staged", quick=True)
    assert row.ok, row.note


def test_wrong_weights_fail_with_a_note_naming_them():
    row = check.check_case(_WrongWeights("cpu"), "cornell_box", CONFIG, "staged", quick=True)
    assert not row.ok
    assert "weight" in row.note


def test_an_error_of_the_backend_is_one_failed_case_with_its_first_line():
    row = check.check_case(_Raises("cpu"), "random-1", CONFIG, "staged", quick=True)
    assert not row.ok
    assert row.note == "RuntimeError: clBuildProgram failed: BUILD_PROGRAM_FAILURE"


def test_a_backend_that_lacks_stages_is_refused_before_it_runs(monkeypatch):
    missing = missing_stages(_Incomplete)
    assert {"oracle", "scan", "refine", "pull", "render"} <= set(missing)
    monkeypatch.setattr(check, "get_backend", lambda name: _Incomplete)
    with pytest.raises(LinkbenchError, match=f"does not implement {len(missing)} stages: "):
        list(check.check_backend("incomplete"))


def test_the_registry_lists_a_backend_that_lacks_stages_as_unavailable():
    entry = BackendEntry("incomplete", "plugin.module:Incomplete", load=lambda: _Incomplete)
    assert not entry.available and entry.devices() == []
    assert entry.error.startswith("plugin.module:Incomplete does not implement ")
    assert "oracle" in entry.error and "render" in entry.error


@pytest.mark.parametrize("ok, code", [(True, 0), (False, 1)])
def test_the_command_exits_by_the_cases(monkeypatch, ok, code):
    rows = [check.CheckRow("cpu", "cornell_box", CONFIG.label(), "staged", True),
            check.CheckRow("cpu", "random-1", CONFIG.label(), "fast", ok, "" if ok else "x")]
    monkeypatch.setattr("framework.cli.commands.check.check_backend", lambda *a: iter(rows))
    result = CliRunner().invoke(app, ["check", "anything"])
    assert result.exit_code == code, result.output
    assert f"{1 + ok} passed, {1 - ok} failed" in result.output
