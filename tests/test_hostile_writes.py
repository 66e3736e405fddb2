"""Hostile conditions around what linkbench writes, and the scenario and cache gaps found with
the hostile files: names too long for their temporaries, full disks, two writers at once,
special files among the outputs, validation gaps of scenarios, huge names, and a tampered
reference cache. Each is one line naming the file (or option), with nothing half written.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time

import pytest

from framework.core.errors import ConfigError, LinkbenchError, ResultsError
from framework.harness.gate import reference_cache
from tests.conftest import CORNELL_BOX, ROOT
from tests.test_hostile_files import (  # noqa: F401  (fixtures)
    FAST,
    _one_line,
    _raises,
    invoke,
    run_dir,
    scenario_text,
    template,
)


# ----- 8: failures after the work ---------------------------------------------------------------
def test_a_name_too_long_for_its_temporary_is_refused_up_front(tmp_path):
    out = tmp_path / ("x" * 250 + ".npz")
    result = invoke("links", CORNELL_BOX, "--bins", 16, "--amin", "1/4", "--out", out)
    assert result.exit_code == 0, result.output
    assert out.is_file()
    longer = tmp_path / ("x" * 300 + ".npz")
    result = invoke("links", CORNELL_BOX, "--bins", 16, "--amin", "1/4", "--out", longer)
    assert isinstance(result.exception, ConfigError), result.output
    assert "at most" in _one_line(result.exception)


def test_a_full_disk_is_one_line_and_keeps_the_old_file(tmp_path, monkeypatch):
    import errno

    from framework.core import atomic
    target = tmp_path / "x.txt"
    target.write_text("old")

    def full(*args, **kwargs):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
    monkeypatch.setattr(atomic.os, "fsync", full)
    with pytest.raises(atomic.OutputWriteError) as info:
        atomic.write_file(target, lambda s: s.write(b"new"))
    assert "No space left" in _one_line(info.value)
    assert target.read_text() == "old" and sorted(p.name for p in tmp_path.iterdir()) == ["x.txt"]


def test_too_little_free_space_is_refused_before_the_work(tmp_path, monkeypatch):
    from framework.core import atomic
    real = os.statvfs

    class Full:
        def __init__(self, path):
            self.f_frsize, self.f_bavail = real(path).f_frsize, 1
    monkeypatch.setattr(atomic.os, "statvfs", Full)
    result = invoke("links", CORNELL_BOX, "--bins", 16, "--amin", "1/4", "--out",
                    tmp_path / "o.npz")
    assert isinstance(result.exception, ConfigError), result.output
    assert "bytes free" in _one_line(result.exception)


def test_a_file_written_meanwhile_is_never_replaced(tmp_path):
    from framework.harness.results.directory import write_atomic
    target = tmp_path / "same.npz"
    target.write_bytes(b"first")
    with pytest.raises(FileExistsError) as info:
        write_atomic(target, b"second", overwrite=False)
    assert isinstance(info.value, LinkbenchError)
    assert target.read_bytes() == b"first" and [p.name for p in tmp_path.iterdir()] == ["same.npz"]


def test_a_second_writer_of_a_run_gets_one_line_naming_the_holder(run_dir):  # noqa: F811
    holder = subprocess.Popen(
        [sys.executable, "-c", "import sys; from framework.harness.results import lock; "
         "lock.lock(sys.argv[1]); print('held', flush=True); sys.stdin.read()",
         str(run_dir)], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
        env={**os.environ, "PYTHONPATH": str(ROOT)})
    try:
        assert holder.stdout.readline().strip() == "held"
        result = invoke("run", run_dir.parent / "s.yaml", "--out", run_dir, "--resume")
        assert isinstance(result.exception, ResultsError), result.output
        assert f"pid {holder.pid}" in _one_line(result.exception)
    finally:
        holder.stdin.close()
        holder.wait(timeout=30)
    result = invoke("run", run_dir.parent / "s.yaml", "--out", run_dir, "--resume")
    assert result.exit_code == 0, result.output  # the lock died with its holder


def test_quality_report_refuses_a_fifo_before_writing_anything(tmp_path):
    from framework.report.quality_report import write_report
    os.mkfifo(tmp_path / "quality.csv")
    error = _raises(lambda: write_report([], tmp_path, "header"))
    assert isinstance(error, LinkbenchError) and "FIFO" in _one_line(error)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["quality.csv"]


# ----- 7: validation gaps ---------------------------------------------------------------------
def test_push_down_as_a_float_is_refused_by_the_scenario_check(tmp_path):
    from framework.harness.sweep.scenario import load_scenario
    path = tmp_path / "s.yaml"
    path.write_text(scenario_text().replace("method: [ar]", "method: [ar], push_down: [1.0]"))
    with pytest.raises(ConfigError) as info:
        load_scenario(path)
    assert info.value.key == "axes.push_down[0]" and "\n" not in str(info.value)


def test_a_missing_scene_file_is_named_not_replaced_by_the_shipped_box(tmp_path):
    from framework.harness.sweep.scenario import load_scenario
    path = tmp_path / "s.yaml"
    path.write_text(scenario_text().replace(f"scene: {CORNELL_BOX}", "scene: cornell_box.json"))
    with pytest.raises(ConfigError) as info:
        load_scenario(path)
    assert "cornell_box.json" in _one_line(info.value) and "missing" in str(info.value)


def test_a_shipped_scene_by_bare_name_still_works(tmp_path):
    from framework.harness.sweep.scenario import load_scenario
    path = tmp_path / "s.yaml"
    path.write_text(scenario_text().replace(f"scene: {CORNELL_BOX}", "scene: cornell_box"))
    assert len(load_scenario(path).scene.faces) > 0


def test_a_float_without_a_dot_is_a_number(tmp_path):
    from framework.core.yamlfile import LOADERS, parse_yaml
    for loader in LOADERS:
        assert parse_yaml("a: 1e-05\nb: -2E3\nc: 1_0\nd: e5", loader=loader) == \
            {"a": 1e-05, "b": -2000.0, "c": 10, "d": "e5"}


def test_merge_keys_are_refused_by_the_strict_loader():
    from framework.core.yamlfile import LOADERS, parse_yaml
    for loader in LOADERS:
        with pytest.raises(ConfigError, match="merge key") as info:
            parse_yaml("a: {<<: {b: 1}, c: 2}", "x.yaml", loader=loader)
        assert info.value.key == "line 1, column 5"


# ----- 9: time ------------------------------------------------------------------------------------
def test_a_huge_scenario_name_is_refused_before_any_work(tmp_path):
    path = tmp_path / "s.yaml"
    path.write_text(scenario_text(name="n" * 100_000))
    started = time.monotonic()
    result = invoke("run", path, "--out", tmp_path / "run")
    assert time.monotonic() - started < FAST
    assert isinstance(result.exception, ConfigError), result.output
    assert "at most 200 characters" in _one_line(result.exception)
    assert not (tmp_path / "run").exists()


# ----- 10: trust in the reference cache -------------------------------------------------------
def _cache_roundtrip(tmp_path, tamper):
    import numpy as np

    from framework.harness.gate.reference_cache import cached_arrays
    path = tmp_path / "key.npz"
    computed = []

    def compute():
        computed.append(1)
        return np.arange(5.0)
    encode, decode = (lambda v: {"x": v}), (lambda a: a["x"])
    cached_arrays(path, compute, encode, decode)
    tamper(path)
    value, read = cached_arrays(path, compute, encode, decode)
    return value, read, len(computed)


def test_an_untouched_cache_file_is_read_back(tmp_path):
    value, read, computed = _cache_roundtrip(tmp_path, lambda path: None)
    assert read and computed == 1 and list(value) == [0, 1, 2, 3, 4]


@pytest.mark.parametrize("how", ["edited", "renamed", "fifo", "no digest"])
def test_a_tampered_reference_cache_is_computed_again(tmp_path, how):
    import numpy as np

    def tamper(path):
        if how == "edited":
            with np.load(path) as arrays:
                kept = dict(arrays)
            kept["x"] = kept["x"] + 1
            np.savez(path, **kept)
        elif how == "renamed":
            from framework.harness.gate.reference_cache import _to_bytes
            # a valid file of another key, copied under this key's name
            path.write_bytes(_to_bytes("other", {"x": np.arange(5.0) + 1}))
        elif how == "fifo":
            path.unlink()
            os.mkfifo(path)
        else:
            np.savez(path, x=np.arange(5.0) + 1)
    if how == "fifo":
        error = _raises(lambda: _cache_roundtrip(tmp_path, tamper))
        assert isinstance(error, LinkbenchError)  # computed, then refused to replace a FIFO
        return
    value, read, computed = _cache_roundtrip(tmp_path, tamper)
    assert not read and computed == 2 and list(value) == [0, 1, 2, 3, 4]


def test_a_full_disk_during_a_run_is_one_line_and_leaves_no_temporary(tmp_path, monkeypatch):
    import errno

    from framework.core import atomic
    monkeypatch.setenv(reference_cache.CACHE_VARIABLE, "off")
    (tmp_path / "s.yaml").write_text(scenario_text())

    def full(*args, **kwargs):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
    monkeypatch.setattr(atomic.os, "fsync", full)
    result = invoke("run", tmp_path / "s.yaml", "--out", tmp_path / "run")
    assert isinstance(result.exception, atomic.OutputWriteError), result.output
    assert "No space left" in _one_line(result.exception)
    assert not [p for p in (tmp_path / "run").rglob("*.tmp")]


def test_a_fifo_in_the_site_directory_is_refused_before_the_work(run_dir):  # noqa: F811
    site = run_dir.parent / "site"
    site.mkdir()
    os.mkfifo(site / "index.html")
    result = invoke("report", run_dir, "--site", site)
    assert isinstance(result.exception, ConfigError), result.output
    assert "FIFO" in _one_line(result.exception)
    assert sorted(p.name for p in site.iterdir()) == ["index.html"]


def test_an_animated_scenario_name_is_bounded_like_a_scenario_name(tmp_path):
    from framework.harness.sweep.animation_file import load_animated_scenario
    from framework.harness.sweep.scenario import MAX_NAME

    shipped = ROOT / "scenarios" / "dynamic.yaml"
    text = shipped.read_text()
    scene = ROOT / "scenarios" / "scenes" / "cornell_box.yaml"
    text = text.replace("scene: scenes/cornell_box.yaml", f"scene: {scene}")
    text = "\n".join(f"name: {'x' * (MAX_NAME + 1)}" if line.startswith("name:") else line
                     for line in text.splitlines())
    path = tmp_path / "long.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=f"name: .*a name of at most {MAX_NAME} characters"):
        load_animated_scenario(path)
