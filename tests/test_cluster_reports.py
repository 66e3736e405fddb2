"""A run over several hosts, without Ray: its options, the hint where Ray is absent, and reports
that keep hosts and cards apart (one section per card) while a one-host run reads as before."""

from __future__ import annotations

import json
import shutil
import sys

import pytest

from framework.harness.results.directory import RunDirectory, point_id
from framework.report.compare import compare_runs
from framework.report.load import by_card, load_run
from framework.report.site import write_site
from framework.report.tables import table1
from tests.test_sweep_exit import _linkbench, _scenario

OTHER_CPU = "Other CPU 9000"


@pytest.mark.parametrize("args, key", [
    (["--address", "local"], "--address"), (["--retries", "1"], "--retries"),
    (["--cluster", "slurm"], "--cluster"), (["--cluster", "ray", "--retries", "-1"], "--retries"),
])
def test_cluster_options_that_do_not_go_together_are_one_line(tmp_path, monkeypatch, capsys,
                                                              args, key):
    out = tmp_path / "run"
    assert _linkbench(monkeypatch, "run", str(_scenario(tmp_path)), "--out", str(out), *args) == 2
    error = capsys.readouterr().err.strip()
    assert len(error.splitlines()) == 1 and key in error and not out.exists()


def test_cluster_ray_without_ray_says_how_to_install_it(tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray then fails, as where absent
    out = tmp_path / "run"
    assert _linkbench(monkeypatch, "run", str(_scenario(tmp_path)), "--out", str(out),
                      "--cluster", "ray", "--address", "local") == 2
    error = capsys.readouterr().err.strip()
    assert "pip install 'linkbench[ray]'" in error and len(error.splitlines()) == 1


def test_a_point_of_a_run_over_several_hosts_names_its_host_first():
    assert point_id("ar-n16-a1_4-p0", "warp", "cuda:0") == "warp__cuda-0__ar-n16-a1_4-p0"
    assert point_id("ar-n16-a1_4-p0", "warp", "cuda:0", "gpu/a") == \
        "gpu_a__warp__cuda-0__ar-n16-a1_4-p0"


@pytest.fixture
def runs(tmp_path, monkeypatch):
    """(a local run, the same points as if measured on hosts gpu-a and gpu-b of two CPUs)."""
    local = tmp_path / "local"
    assert _linkbench(monkeypatch, "run", str(_scenario(tmp_path)), "--out", str(local)) == 0
    two = tmp_path / "two"
    (two / "points").mkdir(parents=True)
    manifest = json.loads((local / "manifest.json").read_text())
    env = manifest["environment"]
    manifest["hosts"] = {"gpu-a": env, "gpu-b": {**env, "host": "gpu-b", "cpu": OTHER_CPU}}
    (two / "manifest.json").write_text(json.dumps(manifest))
    for path in sorted((local / "points").glob("*.json")):
        for host in manifest["hosts"]:
            document = json.loads(path.read_text())
            document["summary"]["host"] = host
            for row in document["rows"]:
                row["host"] = host
            (two / "points" / f"{host}__{path.name}").write_text(json.dumps(document))
    return local, two


def test_a_run_over_several_hosts_is_reported_by_host_and_card(runs, tmp_path):
    m = load_run(runs[1])
    assert sorted(set(m.summaries["device"])) == ["cpu@gpu-a", "cpu@gpu-b"]
    assert m.context["cards"]["reference:cpu@gpu-b"] == OTHER_CPU
    titles = [title for title, _ in by_card(m)]
    assert len(titles) == 2 and f"{OTHER_CPU} (gpu-b)" in titles
    assert all(len(part.summaries) == 2 for _, part in by_card(m))
    headings = [block.title for block in table1(m).blocks if block.backend == "reference"]
    assert f"reference on cpu@gpu-b ({OTHER_CPU})" in headings and len(headings) == 2
    write_site(m, tmp_path / "site")
    page = (tmp_path / "site" / "index.html").read_text()
    assert all(f"<h2>{title}</h2>" in page for title in titles)
    same = compare_runs(m, m)
    assert set(same.frame["device"]) == {"cpu@gpu-a", "cpu@gpu-b"} and not same.only_a


def test_a_one_host_run_reads_as_before(runs):
    m = load_run(runs[0])
    assert set(m.summaries["device"]) == {"cpu"}
    assert by_card(m) == [("", m)]
    assert all(block.heading is None for block in table1(m).blocks if block.backend != "all")
    assert RunDirectory(runs[0]).manifest().get("hosts") is None


def test_a_run_of_an_older_schema_without_hosts_still_reads(runs, tmp_path):
    old = tmp_path / "old"
    shutil.copytree(runs[0], old)
    for path in [old / "manifest.json", *(old / "points").glob("*.json")]:
        document = json.loads(path.read_text())
        document["schema_version"] = 4
        document.get("summary", {}).pop("host", None)
        for row in document.get("rows", []):
            row.pop("host")
        path.write_text(json.dumps(document))
    m = load_run(old)
    assert len(m.summaries) == 2 and m.summaries["host"].isna().all()


def test_an_address_where_no_head_answers_is_one_line_at_once(tmp_path, monkeypatch, capsys):
    import socket
    pytest.importorskip("ray", reason="Ray is not installed (pip install 'linkbench[ray]')")
    with socket.socket() as probe:  # a port nothing listens on once closed
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    address = f"127.0.0.1:{port}"
    assert _linkbench(monkeypatch, "run", str(_scenario(tmp_path)), "--out",
                      str(tmp_path / "run"), "--cluster", "ray", "--address", address) == 2
    error = capsys.readouterr().err.strip()
    assert len(error.splitlines()) == 1 and address in error and "ray start --head" in error
