"""Provenance of a run: the commit only from this project's own repository, and the versions of
every installed backend plugin."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from framework.harness.measure import environment as env

ROOT = Path(__file__).resolve().parents[1]
GIT = shutil.which("git")
needs_git = pytest.mark.skipif(GIT is None, reason="git is not installed")


def _git(cwd: Path, *args: str) -> str:
    done = subprocess.run(["git", "-c", "user.name=t", "-c", "user.email=t@t", *args], cwd=cwd,
                          capture_output=True, text=True, check=True)
    return done.stdout.strip()


def _foreign_repo(tmp_path: Path) -> tuple[Path, str]:
    """A git repository of another project, with one commit; returns it and its commit."""
    repo = tmp_path / "other"
    repo.mkdir()
    (repo / "pyproject.toml").write_text('[project]\nname = "someone-else"\nversion = "1"\n')
    _git(repo, "init", "-q")
    _git(repo, "add", "pyproject.toml")
    _git(repo, "commit", "-q", "-m", "other project")
    return repo, _git(repo, "rev-parse", "HEAD")


def _copy_of_the_tree(into: Path) -> Path:
    """This project's pyproject.toml and framework/ copied into ``into`` (not committed)."""
    copy = into / "vendored" / "linkbench"
    copy.mkdir(parents=True)
    shutil.copy(ROOT / "pyproject.toml", copy / "pyproject.toml")
    shutil.copytree(ROOT / "framework", copy / "framework",
                    ignore=shutil.ignore_patterns("__pycache__"))
    return copy


@needs_git
def test_a_copy_inside_another_repository_records_unknown(tmp_path, monkeypatch):
    monkeypatch.delenv("LINKBENCH_COMMIT", raising=False)
    repo, foreign = _foreign_repo(tmp_path)
    copy = _copy_of_the_tree(repo)
    assert env.git_commit(copy) == "unknown"
    # the same through the copy's own module, as a run from that copy records it
    code = "from framework.harness.measure.environment import git_commit; print(git_commit())"
    child = {k: v for k, v in os.environ.items() if k != "LINKBENCH_COMMIT"}
    child["PYTHONPATH"] = str(copy)
    out = subprocess.run([sys.executable, "-c", code], cwd=copy, env=child,
                         capture_output=True, text=True, check=True).stdout.strip()
    assert out == "unknown", f"recorded {out!r} (the foreign commit is {foreign}), expected unknown"


@needs_git
def test_a_repository_of_another_name_at_the_top_records_unknown(tmp_path, monkeypatch):
    monkeypatch.delenv("LINKBENCH_COMMIT", raising=False)
    repo, _ = _foreign_repo(tmp_path)
    assert env.git_commit(repo) == "unknown"


def test_linkbench_commit_names_the_commit_where_set(tmp_path, monkeypatch):
    monkeypatch.setenv("LINKBENCH_COMMIT", "abc1234")
    assert env.git_commit(tmp_path) == "abc1234"
    assert env.environment()["commit"] == "abc1234"


def test_no_repository_records_unknown(tmp_path, monkeypatch):
    monkeypatch.delenv("LINKBENCH_COMMIT", raising=False)
    monkeypatch.setenv("GIT_CEILING_DIRECTORIES", str(tmp_path))
    shutil.copy(ROOT / "pyproject.toml", tmp_path / "pyproject.toml")
    assert env.git_commit(tmp_path) == "unknown"


@needs_git
def test_this_repository_records_its_commit(monkeypatch):
    monkeypatch.delenv("LINKBENCH_COMMIT", raising=False)
    if subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True).returncode:
        pytest.skip("these sources are not a git checkout")
    head = _git(ROOT, "rev-parse", "HEAD")
    assert env.git_commit(ROOT).removesuffix("+dirty") == head
    assert env.git_commit() == env.git_commit(ROOT)


def test_the_project_name_is_read_from_the_project_table(tmp_path):
    pyproject = tmp_path / "pyproject.toml"
    pyproject.write_text('[tool.x]\nname = "linkbench"\n\n[project]\nname = "other"\n')
    assert env._project_name(pyproject) == "other"
    pyproject.write_text("[project\nname = ")
    assert env._project_name(pyproject) is None
    assert env._project_name(tmp_path / "absent.toml") is None


def test_without_tomllib_the_project_table_is_read_all_the_same(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "tomllib", None)  # Python 3.10: import tomllib fails
    pyproject = tmp_path / "pyproject.toml"
    pyproject.write_text('[tool.x]\nname = "linkbench"\n\n[project]\nversion = "1"\n'
                         'name = "other"\n\n[tool.y]\nname = "linkbench"\n')
    assert env._project_name(pyproject) == "other"
    shutil.copy(ROOT / "pyproject.toml", pyproject)
    assert env._project_name(pyproject) == "linkbench"


def _fake_plugin(site: Path) -> None:
    """A distribution ``linkbench-fake-plugin`` 4.5.6 declaring backend ``fakebe``."""
    info = site / "linkbench_fake_plugin-4.5.6.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: linkbench-fake-plugin\n"
                                   "Version: 4.5.6\n")
    (info / "entry_points.txt").write_text("[linkbench.backends]\nfakebe = fake_plugin:Backend\n")


def test_the_manifest_records_every_backend_plugin(tmp_path, monkeypatch):
    _fake_plugin(tmp_path)
    monkeypatch.syspath_prepend(str(tmp_path))
    plugins = env.backend_plugins()
    assert plugins["fakebe"] == {"distribution": "linkbench-fake-plugin", "version": "4.5.6",
                                 "target": "fake_plugin:Backend"}
    assert plugins["reference"]["distribution"] == "linkbench"
    packages = env._packages(plugins)
    assert packages["linkbench-fake-plugin"] == "4.5.6"
    assert set(env.PACKAGES) <= set(packages)
    monkeypatch.setattr(env, "backend_inventory", lambda names=None: {})  # registry cache untouched
    manifest = env.environment()
    assert manifest["backend_plugins"]["fakebe"]["version"] == "4.5.6"
    assert manifest["packages"]["linkbench-fake-plugin"] == "4.5.6"
