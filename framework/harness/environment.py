"""Environment metadata stored with every run: host, Python, library versions, commit, devices."""

from __future__ import annotations

import datetime as dt
import importlib.metadata
import os
import platform
import subprocess
from pathlib import Path
from typing import Any

from framework.core import probe
from framework.core.registry import registry
from framework.core.switches import switches_set
from framework.harness.device_state import cpu_state

PACKAGES = ("linkbench", "numpy", "pandas", "warp-lang", "torch", "pyopencl", "PyYAML",
            "nvidia-ml-py", "ray")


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


def _git_commit() -> str | None:
    """The checkout's commit (``+dirty`` with uncommitted changes to tracked files); the
    variable LINKBENCH_COMMIT, where set, names it instead, for a copy of the sources whose git
    metadata is not theirs (an exported tree, a copy on another machine)."""
    if os.environ.get("LINKBENCH_COMMIT"):
        return os.environ["LINKBENCH_COMMIT"]
    root = Path(__file__).resolve().parents[2]  # the checkout, above framework/
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True,
                             text=True, timeout=5, check=False)
    except (OSError, subprocess.SubprocessError):
        return None
    if out.returncode != 0:
        return None
    dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=root,
                           capture_output=True, text=True, timeout=5, check=False).stdout.strip()
    return out.stdout.strip() + ("+dirty" if dirty else "")


def backend_inventory() -> dict[str, Any]:
    """Per registered backend: available or why not, and its devices with descriptions and
    the verdict of their probe (``unusable``: the cause in one line, None for a device that
    works; ``framework.core.probe``)."""
    inventory: dict[str, Any] = {}
    for name, entry in registry().items():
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


def environment() -> dict[str, Any]:
    """Everything that identifies where and with what a run was made."""
    import os
    return {
        "date": dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds"),
        "host": platform.node(), "platform": platform.platform(), "cpu": _cpu_model(),
        "cpu_count": os.cpu_count(), "python": platform.python_version(),
        "packages": {p: _version(p) for p in PACKAGES}, "commit": _git_commit(),
        "backends": backend_inventory(), "cpu_state": cpu_state(), "switches": switches_set(),
    }
