"""Environment metadata stored with every run: host, Python, library versions, commit, devices."""

from __future__ import annotations

import datetime as dt
import importlib.metadata
import os
import platform
import re
import subprocess
from pathlib import Path
from collections.abc import Collection
from typing import Any

from framework.core import probe
from framework.core.registry import ENTRY_POINT_GROUP, registry
from framework.core.switches import switches_set
from framework.harness.measure.device_state import cpu_state

PACKAGES = ("linkbench", "numpy", "pandas", "warp-lang", "torch", "pyopencl", "PyYAML",
            "nvidia-ml-py", "ray")
PROJECT = "linkbench"  # the [project] name of this project's pyproject.toml
SOURCES = Path(__file__).resolve().parents[3]  # the directory above framework/


def _version(package: str) -> str | None:
    try:
        return importlib.metadata.version(package)
    except importlib.metadata.PackageNotFoundError:
        return None


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _project_name(pyproject: Path) -> str | None:
    """The ``[project]`` name of ``pyproject`` (a pyproject.toml), or None where it has none."""
    try:
        text = pyproject.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError):
        return None
    try:
        import tomllib
    except ImportError:  # Python 3.10: the name line of the [project] table is enough
        table = re.search(r"^\[project\]\s*$(.*?)(?=^\[|\Z)", text, re.M | re.S)
        name = table and re.search(r"^name\s*=\s*[\"']([^\"']+)[\"']", table.group(1), re.M)
        return name.group(1) if name else None
    try:
        name = tomllib.loads(text).get("project", {}).get("name")
    except tomllib.TOMLDecodeError:
        return None
    return name if isinstance(name, str) else None


def _git(root: Path, *args: str) -> str | None:
    """The output of ``git args`` run in ``root``, or None where git is absent or fails."""
    try:
        out = subprocess.run(["git", *args], cwd=root, capture_output=True, text=True,
                             timeout=5, check=False)
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() if out.returncode == 0 else None


def _own_repository(root: Path) -> bool:
    """Whether the git repository found from ``root`` is this project's own: its top level is
    ``root`` itself and holds a pyproject.toml whose ``[project]`` name is ``linkbench`` (a copy
    of the sources inside another repository is not)."""
    top = _git(root, "rev-parse", "--show-toplevel")
    if not top or Path(top).resolve() != root.resolve():
        return False
    return _project_name(root / "pyproject.toml") == PROJECT


def git_commit(root: Path = SOURCES) -> str:
    """The commit of the sources under ``root`` (``+dirty`` with uncommitted changes to tracked
    files), read from git only where the repository is this project's own; else the variable
    LINKBENCH_COMMIT where set (an exported tree, a copy on another machine), else ``unknown``."""
    if os.environ.get("LINKBENCH_COMMIT"):
        return os.environ["LINKBENCH_COMMIT"]
    if not _own_repository(root):
        return "unknown"
    head = _git(root, "rev-parse", "HEAD")
    if head is None:
        return "unknown"
    dirty = _git(root, "status", "--porcelain", "--untracked-files=no")
    return head + ("+dirty" if dirty else "")


def backend_plugins() -> dict[str, dict[str, str | None]]:
    """Per entry point of the ``linkbench.backends`` group, installed or not importable: the
    distribution that declares it and that distribution's version (None where unknown), and
    the object it names. First-party backends name the ``linkbench`` distribution."""
    plugins: dict[str, dict[str, str | None]] = {}
    for point in sorted(importlib.metadata.entry_points(group=ENTRY_POINT_GROUP),
                        key=lambda point: point.name):
        dist = getattr(point, "dist", None)
        name = dist.metadata["Name"] if dist is not None else None
        plugins[point.name] = {"distribution": name,
                               "version": dist.version if dist is not None else None,
                               "target": point.value}
    return plugins


def _packages(plugins: dict[str, dict[str, str | None]]) -> dict[str, str | None]:
    """The versions of ``PACKAGES`` and of every distribution that declares a backend plugin."""
    packages = {p: _version(p) for p in PACKAGES}
    for plugin in plugins.values():
        if plugin["distribution"] and plugin["distribution"] not in packages:
            packages[plugin["distribution"]] = plugin["version"]
    return packages


def backend_inventory(names: Collection[str] | None = None) -> dict[str, Any]:
    """Per registered backend (of ``names``; None: all, each imported): available or why not,
    and its devices with descriptions and the verdict of their probe (``unusable``: the cause
    in one line, None for a device that works; ``framework.core.probe``)."""
    inventory: dict[str, Any] = {}
    for name, entry in registry().items():
        if names is not None and name not in names:
            continue
        if not entry.available:
            inventory[name] = {"available": False, "error": entry.error}
            continue
        try:
            devices = [{"name": d.name, "kind": d.kind, "description": d.description,
                        "unusable": probe.failure(entry.cls, d.name)} for d in entry.devices()]
            inventory[name] = {"available": True, "devices": devices,
                               "absent": list(entry.cls.absent_devices())}
        except Exception as error:  # a broken driver is reported, not hidden
            inventory[name] = {"available": False, "error": f"{type(error).__name__}: {error}"}
    return inventory


def environment(backends: Collection[str] | None = None) -> dict[str, Any]:
    """Everything that identifies where and with what a run was made; the inventory of the
    ``backends`` it uses (None: every registered one), whose libraries alone it imports."""
    plugins = backend_plugins()
    return {
        "date": dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds"),
        "host": platform.node(), "platform": platform.platform(), "cpu": _cpu_model(),
        "cpu_count": os.cpu_count(), "python": platform.python_version(),
        "packages": _packages(plugins), "backend_plugins": plugins, "commit": git_commit(),
        "backends": backend_inventory(backends), "cpu_state": cpu_state(), "switches": switches_set(),
    }
