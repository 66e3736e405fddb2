"""What must match for two runs to be compared fairly: card, driver, clocks, measure settings.

``run_context`` gathers, per backend:device, the card (the GPU's name from NVML where recorded,
else the device's description; the CPU's model for CPU devices), the driver, and the timing
methods of the measured rows, plus the run's measure settings and commit. ``context_differences``
names what differs between two runs (``compare`` warns, and with ``--strict`` refuses).
"""

from __future__ import annotations

from typing import Any

import pandas as pd

from framework.core.stages import key_label


def _inventory(environment: dict[str, Any]) -> dict[str, dict[str, Any]]:
    """backend:device -> its inventory entry; with several ``hosts`` (a cluster run),
    backend:device@host, each with its host's CPU model as ``cpu``."""
    hosts = environment.get("hosts") or {}
    if len(hosts) > 1:
        return {f"{key}@{host}": {**device, "cpu": (env or {}).get("cpu")}
                for host, env in hosts.items() for key, device in _inventory(env or {}).items()}
    found = {}
    for backend, entry in (environment.get("backends") or {}).items():
        for device in entry.get("devices", []) if isinstance(entry, dict) else []:
            if isinstance(device, dict):
                found[f"{backend}:{device.get('name')}"] = device
    return found


def _from_states(states: dict[str, dict[str, Any]], key: str, name: str) -> str | None:
    gpu = ((states.get(key) or {}).get("before") or {}).get("gpu") or {}
    return gpu.get(name)


def run_context(environment: dict[str, Any], measure: Any, rows: pd.DataFrame,
                states: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """The comparable context of one run.

    Args:
        environment: the manifest's environment.
        measure: the run's measure settings (resolved, or as written in the scenario).
        rows: its timing rows; states: backend:device -> a point's device state.
    """
    inventory = _inventory(environment)
    measured = rows[rows["phase"] == "measure"]
    targets = sorted({f"{b}:{d}" for b, d in zip(measured["backend"], measured["device"])})
    cards, drivers, timing = {}, {}, {}
    for key in targets:
        device = inventory.get(key, {})
        cpu = device.get("kind") == "cpu" or key.partition("@")[0].endswith(":cpu")
        cards[key] = _from_states(states, key, "name") or (
            device.get("cpu") or environment.get("cpu") if cpu else device.get("description")) or "?"
        drivers[key] = _from_states(states, key, "driver") or "-"
        backend, _, name = key.partition(":")
        chosen = measured[(measured["backend"] == backend) & (measured["device"] == name)]
        timing[key] = ",".join(sorted({str(t) for t in chosen["timing"].dropna()}))
    return {"commit": environment.get("commit") or "-", "switches": environment.get("switches") or {},
            "cards": cards, "drivers": drivers,
            "timing": timing, "measure": measure, "cpu_count": environment.get("cpu_count")}


def context_differences(a, b) -> tuple[list[str], tuple[str, str]]:
    """What differs between runs ``a`` and ``b`` (``Measurements``), and their commits."""
    ca, cb = a.context or {}, b.context or {}
    lines = []
    for what in ("cards", "drivers", "timing"):
        left, right = ca.get(what) or {}, cb.get(what) or {}
        for key in sorted(set(left) & set(right)):
            if left[key] != right[key]:
                lines.append(f"{what[:-1] if what != 'timing' else 'timing method'} of {key_label(key)}: "
                             f"{left[key]!r} in A, {right[key]!r} in B")
    if ca.get("switches", {}) != cb.get("switches", {}):
        lines.append(f"switches: {ca.get('switches') or 'none'} in A, {cb.get('switches') or 'none'} in B")
    if ca.get("measure") != cb.get("measure"):
        lines.append(f"measure settings: {ca.get('measure')!r} in A, {cb.get('measure')!r} in B")
    return lines, (ca.get("commit", "-"), cb.get("commit", "-"))


def busy_warnings(a, b) -> list[str]:
    """Runs during which the machine was busy (1-minute load average at least half its
    cores): other work shifts times between runs more than repetitions within a run show."""
    lines = []
    for side, run in (("A", a), ("B", b)):
        context = run.context or {}
        load, cores = context.get("busiest_load"), context.get("cpu_count")
        if load is not None and cores and load >= cores / 2:
            lines.append(f"{side} ran on a busy machine (load average up to {load:g} on {cores} "
                         "cores); its differences may be other work's")
    return lines
