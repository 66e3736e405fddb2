"""``linkbench profile BACKEND``: where a backend's time goes in one fast-mode frame.

Runs ``framework.harness.measure.kernel_profile`` on one device and prints, per phase (link creation,
direct light, one bounce, render), the fast call's wall time, the kernels' summed device time
and the costliest kernels; ``--out`` keeps the profile as JSON.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Optional

import typer

from framework.core.atomic import check_outputs, write_file
from framework.core.errors import ConfigError
from framework.core.registry import get_backend, pick_device
from framework.harness.measure.kernel_profile import CASES, REPS, profile


def profile_lines(result: dict) -> list[str]:
    """The profile as text: a heading with NP and NL, then per phase its wall and kernel times
    (or that the backend timed none: ``Backend.kernel_times`` left empty) and one line per
    costliest kernel (device ms, calls, name)."""
    lines = [f"== {result['backend']} {result['device']} case={result['case']} "
             f"NP={result['NP']} NL={result['NL']} (lc kernels of the {result['lc_kernels_of']})"]
    for phase, row in result["phases"].items():
        kernels = (f"kernels {row['kernel_ms']:.3f} ms in {row['kernels']} launches"
                   if row["kernels"] else "no kernel times from this backend on this device")
        lines.append(f"-- {phase}: wall {row['wall_ms']:.3f} ms (fast call), {kernels}")
        lines.extend(f"   {item['ms']:8.3f} ms {item['calls']:5d}x  {item['name']}"
                     for item in row["top"])
    return lines


def _json(result: dict) -> bytes:
    """The profile as JSON; a phase without a fused call has a wall time of null."""
    def finite(value):
        return None if isinstance(value, float) and math.isnan(value) else value
    phases = {phase: {key: finite(value) for key, value in row.items()}
              for phase, row in result["phases"].items()}
    return json.dumps({**result, "phases": phases}, indent=1).encode()


def profile_command(
        backend: str = typer.Argument(..., help="A registered backend's name."),
        device: Optional[str] = typer.Option(None, help="Device name or kind (default: the "
                                             "backend's first usable device)."),
        case: str = typer.Option("fast", help="fast (the box at 256 bins, A_min 1/1024, AR) "
                                 "or dynamic (the dynamic scenario at t = 0.4 s)."),
        out: Optional[Path] = typer.Option(None, help="Write the profile as JSON here (never "
                                           "overwritten without --force)."),
        force: bool = typer.Option(False, "--force", metavar="", help="Overwrite --out."),
        reps: int = typer.Option(REPS, min=1, help="Timed calls per phase's wall time.")) -> None:
    """Kernel times per phase of one fast-mode frame of BACKEND on one device."""
    if case not in CASES:
        raise ConfigError("command line", "--case", case, " or ".join(CASES))
    check_outputs({"--out": out}, force)
    name = pick_device(get_backend(backend), device or "all").name
    result = profile(backend, name, case, reps)
    for line in profile_lines(result):
        typer.echo(line)
    if out is not None:
        payload = _json(result)
        write_file(out, lambda stream: stream.write(payload), overwrite=force)
        typer.echo(f"-> {out}")


def register(app: typer.Typer) -> None:
    app.command("profile")(profile_command)
