"""Card archives: reports/gpu/publish.sh on the CPU, pages made from archives byte for byte,
committed pages against their archives, tampered archives refused, and the README's
performance figures against the archives."""

from __future__ import annotations

import io
import json
import os
import re
import shutil
import subprocess
import sys
import tarfile
from pathlib import Path

import pytest

from framework.core.errors import ConfigError, ResultsError
from framework.harness.results import archive as sealing
from framework.report import archive as reading
from framework.report.figures import (PERFORMANCE_BEGIN, PERFORMANCE_END, archives_under,
                                      latest, main as figures_main)

# The publication runs on reference and Warp's CPU device (and a backend that does not exist).
pytest.importorskip("warp", reason="Warp is not installed (pip install 'linkbench[warp]'): the "
                                   "CPU publication runs on it")

ROOT = Path(__file__).resolve().parents[1]
REPORTS = ROOT / "reports"
TINY = """name: tiny
scene: {scene}
axes: {{bins: [64], a_min: [1/16], method: [ar, iv], backend: [all], device: [all]}}
measure: {{modes: [staged], warmup: 0, repeats: 4, bounces: 1}}
"""


def _linkbench(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(ROOT), "LINKBENCH_PYTHON": sys.executable}
    return subprocess.run([sys.executable, "-m", "framework", *args], cwd=ROOT, env=env,
                          capture_output=True, text=True, check=check, timeout=300)


@pytest.fixture(scope="module")
def cpu_archive(tmp_path_factory) -> Path:
    """A small CPU archive, published in two sittings: a one-point scenario on reference and
    warp, and a backend that does not exist (its parts fail, and are recorded), left unsealed;
    then resumed with the dynamic scene's frames on each."""
    out = tmp_path_factory.mktemp("publish")
    scenario = out / "tiny.yaml"
    scenario.write_text(TINY.format(scene=ROOT / "scenarios/scenes/cornell_box.yaml"))
    first = _publish(out, "--scenarios", str(scenario), "--parts", "run", "--no-pack")
    assert "continue with --resume" in first and not list((out / "archives").glob("*.tar.gz"))
    again = _publish(out, "--scenarios", str(scenario), "--parts", "run", "--no-pack")
    assert again is None  # an unfinished publication is never started over
    resumed = _publish(out, "--scenarios", str(scenario), "--parts", "run frames", "--resume")
    assert "== tiny-warp: ended ok before, kept" in resumed
    assert "== tiny-nosuch (run)" in resumed  # a failed part runs again
    (archive,) = (out / "archives").glob("*.tar.gz")
    return archive


def _publish(out: Path, *args: str) -> str | None:
    """publish.sh's output on the CPU backends reference, warp and nosuch; None if it refused
    to start (exit 2)."""
    env = {**os.environ, "PYTHONPATH": str(ROOT), "LINKBENCH_PYTHON": sys.executable}
    done = subprocess.run(["bash", str(REPORTS / "gpu/publish.sh"), str(out / "archives"),
                           "--device", "cpu", "--backends", "reference warp nosuch", *args,
                           "--timeout", "120", "--frames", "2", "--small", "--allow-dirty"],
                          cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
    if done.returncode == 2 and "pass --resume" in done.stderr:
        return None
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]
    return done.stdout


def _files(directory: Path) -> dict[str, bytes]:
    return {p.relative_to(directory).as_posix(): p.read_bytes()
            for p in sorted(directory.rglob("*")) if p.is_file()}


def test_publish_records_every_part_with_its_status(cpu_archive):
    with reading.opened(cpu_archive) as archive:
        manifest = archive.manifest
        statuses = {p["name"]: p["status"] for p in manifest["parts"]}
        assert statuses == {"tiny-reference": "ok", "tiny-warp": "ok", "tiny-nosuch": "failed",
                            "dynamic-reference": "ok", "dynamic-warp": "ok",
                            "dynamic-nosuch": "failed"}
        run = json.loads((archive.root / "runs/tiny-warp/manifest.json").read_text())
    commit, clean = sealing.tree_state()
    assert manifest["commit"] == commit and manifest["tree"] == ("clean" if clean else "dirty")
    assert "+dirty" not in manifest["commit"]
    assert run["environment"]["commit"].split("+")[0] == commit
    assert manifest["card"]["kind"] == "cpu" and manifest["started"] <= manifest["ended"]


def test_site_from_an_archive_is_the_same_bytes_twice(cpu_archive, tmp_path):
    pages = []
    for name in ("first", "second"):
        _linkbench("report", str(cpu_archive), "--site", str(tmp_path / name / "page"),
                   "--plotly-js", str(tmp_path / name / "plotly.gz.js"))
        pages.append(_files(tmp_path / name / "page"))
    assert pages[0] == pages[1]
    assert {"README.md", "dynamic.md", "frames.png", "figures.json",
            "runs/tiny-warp/table1.md", "runs/tiny-warp/links_per_second.png"} <= set(pages[0])
    index = pages[0]["README.md"].decode()
    assert "| tiny-nosuch | run | **failed** |" in index and str(tmp_path) not in index


def test_directory_archive_reads_as_its_tar(cpu_archive, tmp_path):
    unpacked = tmp_path / "unpacked"
    with tarfile.open(cpu_archive) as tar:
        tar.extractall(unpacked, filter="data")
    with reading.opened(unpacked) as archive:
        assert len(archive.parts("run")) == 2


def _tampered(tmp_path: Path, member: tarfile.TarInfo, data: bytes = b"") -> Path:
    path = tmp_path / "tampered.tar.gz"
    with tarfile.open(path, "w:gz") as tar:
        manifest = json.dumps({"archive_version": 1}).encode()
        info = tarfile.TarInfo("archive.json")
        info.size = len(manifest)
        tar.addfile(info, io.BytesIO(manifest))
        member.size = len(data) if member.isreg() else 0
        tar.addfile(member, io.BytesIO(data) if member.isreg() else None)
    return path


def _symlink() -> tarfile.TarInfo:
    info = tarfile.TarInfo("runs/x/manifest.json")
    info.type, info.linkname = tarfile.SYMTYPE, "/etc/passwd"
    return info


@pytest.mark.parametrize("member, expected", [
    (tarfile.TarInfo("../escape.txt"), "leads out of the archive"),
    (tarfile.TarInfo("/etc/cron.d/x"), "leads out of the archive"),
    (_symlink(), "is a link"),
])
def test_tampered_archive_is_refused_with_one_line(tmp_path, member, expected):
    path = _tampered(tmp_path, member, b"x")
    done = _linkbench("report", str(path), "--site", str(tmp_path / "site"), check=False)
    assert done.returncode == 2 and expected in done.stderr
    assert len(done.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "escape.txt").exists()


def test_oversize_member_is_refused(tmp_path, monkeypatch):
    monkeypatch.setattr(reading, "MAX_BYTES", 64)
    path = _tampered(tmp_path, tarfile.TarInfo("runs/big.csv"), b"0" * 65)
    with pytest.raises(ResultsError, match="65 bytes, expected at most 64"):
        with reading.opened(path):
            pass


def test_symlink_in_an_archive_directory_is_refused(tmp_path):
    (tmp_path / "a").mkdir()
    (tmp_path / "a/archive.json").write_text("{}")
    (tmp_path / "a/points").symlink_to("/etc")
    with pytest.raises(ResultsError, match="a symlink"):
        with reading.opened(tmp_path / "a"):
            pass


def test_dirty_tree_is_refused_unless_allowed(tmp_path, monkeypatch):
    monkeypatch.setattr(sealing, "tree_state", lambda root=None: ("a" * 40, False))
    with pytest.raises(ConfigError, match="a clean tree"):
        sealing.begin(tmp_path / "s", "cpu", "publish", allow_dirty=False)
    assert sealing.begin(tmp_path / "s", "cpu", "publish", allow_dirty=True)["tree"] == "dirty"
    monkeypatch.setattr(sealing, "tree_state", lambda root=None: ("b" * 40, False))
    with pytest.raises(ConfigError, match="the tree the parts ran on"):
        sealing.seal(tmp_path / "s")


def _committed() -> list[Path]:
    archives = archives_under(REPORTS)
    assert archives, "no archive under reports/<card>/; publish one (reports/gpu/publish.sh)"
    return archives


def test_committed_pages_equal_their_archives(tmp_path):
    for archive in _committed():
        relative = archive.relative_to(REPORTS)
        page = REPORTS / str(relative).removesuffix(".tar.gz")
        again = tmp_path / "reports" / str(relative).removesuffix(".tar.gz")
        _linkbench("report", str(archive), "--site", str(again), "--plotly-js",
                   str(tmp_path / "reports/plotly.gz.js"))
        committed, made = _files(page), _files(again)
        differ = sorted(n for n in set(committed) | set(made)
                        if not _same(n, committed.get(n), made.get(n)))
        assert not differ, f"{page}: differs from its archive in {differ[:10]}"


def _same(name: str, committed: bytes | None, made: bytes | None) -> bool:
    """Whether a committed page file equals the one made again: byte for byte, but for a PNG,
    whose bytes a new matplotlib release may change, the same size with at most 1 % of its
    pixels off by more than a tenth (the numbers it draws are compared in the tables)."""
    if committed == made or committed is None or made is None or not name.endswith(".png"):
        return committed == made
    import numpy as np
    from matplotlib.image import imread

    before, after = imread(io.BytesIO(committed)), imread(io.BytesIO(made))
    if before.shape != after.shape:
        return False
    off = np.abs(before.astype(float) - after.astype(float)).max(axis=-1) > 0.1
    return off.mean() <= 0.01


def test_committed_archives_name_commits_of_this_repository():
    if shutil.which("git") is None or not (ROOT / ".git").exists():
        pytest.skip("outside a git checkout: the archives' commits cannot be looked up")
    for path in _committed():
        with reading.opened(path) as archive:
            commit, tree = archive.manifest["commit"], archive.manifest["tree"]
        found = subprocess.run(["git", "cat-file", "-e", f"{commit}^{{commit}}"], cwd=ROOT,
                               capture_output=True, check=False)
        assert found.returncode == 0, f"{path}: commit {commit} is not in this repository"
        assert tree == "clean", f"{path}: made from a {tree} tree"


def test_readme_quotes_only_archived_figures():
    assert figures_main([str(REPORTS), str(ROOT / "README.md"), "--check"]) == 0
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    section = readme[readme.index(PERFORMANCE_BEGIN):readme.index(PERFORMANCE_END)]
    cards = {c["card"]: c for c in latest(REPORTS)}
    card = None
    for line in section.splitlines():
        card = line[4:].rsplit(",", 1)[0] if line.startswith("### ") else card
        if not line.startswith("| ") or line.startswith(("| backend", "| dynamic")):
            continue
        figures = cards[card]
        known = {str(v) for r in [*figures["runs"], *figures["frames"]] for v in r.values()}
        for number in re.findall(r"(?<![\w/.:])\d+(?:\.\d+)?(?![\w/])", line):
            assert number in known, f"README: {number} in {line!r} is no figure of {card}"


def _png(heights, software: str) -> bytes:
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib import pyplot as plt

    figure, axes = plt.subplots(figsize=(4, 3), dpi=80)
    axes.bar(range(len(heights)), heights)
    out = io.BytesIO()
    figure.savefig(out, format="png", metadata={"Software": software})
    plt.close(figure)
    return out.getvalue()


def test_a_png_is_the_same_figure_by_its_pixels_not_its_bytes():
    drawn = _png([1, 2, 3], "one release")
    assert _same("a.png", drawn, _png([1, 2, 3], "another release"))
    assert drawn != _png([1, 2, 3], "another release")
    assert not _same("a.png", drawn, _png([1, 3, 2], "one release"))
    assert not _same("a.md", b"1", b"2") and not _same("a.png", drawn, None)
