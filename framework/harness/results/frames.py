"""Per-frame results of ``linkbench animate``: tidy tables and the frame-rate summary.

A results directory holds, written atomically and never overwritten:
    frames.csv    one row per frame x phase (scene, lc, direct, it, render, device, frame) the
                  frame timed: ms, NP, NL
    stages.csv    one row per frame x stage, with the stage's phase
    frames.json   schema version, manifest (command, scenario, environment), summary, both tables

The frame rate is ``1000 / frame ms`` of each frame (host wall time of the whole frame); the
summary gives its median and the worst (slowest) frame.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from framework.core.config import format_amin
from framework.core.errors import ResultsError
from framework.core.safe_read import load_json
from framework.core.yamlfile import short
from framework.dynamic.frames import HOST_TIMING, PHASES, FrameResult, phase_of
from framework.harness.results.directory import write_atomic
from framework.harness.results.schema import INT, NUMBER, TEXT, ListOf, MappingOf, check

SCHEMA_VERSION = 1
FRAMES_DOCUMENT = MappingOf(required=("summary", "frames"), known={
    "summary": MappingOf(required=("frames", "fps_median", "fps_worst", "median_ms", "NP", "NL"),
                         known={"frames": INT, "fps_median": NUMBER, "fps_worst": NUMBER,
                                "median_ms": MappingOf(NUMBER), "NP": ListOf(INT),
                                "NL": ListOf(INT)}),
    "frames": ListOf(MappingOf(known={"ms": NUMBER, "NP": INT, "NL": INT, "phase": TEXT})),
    "manifest": MappingOf()})
FILES = ("frames.csv", "stages.csv", "frames.json")
KEY_COLUMNS = ("run_id", "scenario", "backend", "device", "bins", "a_min", "a_min_label",
               "method", "push_down", "bounces", "width", "height", "frame", "t")
FRAME_COLUMNS = KEY_COLUMNS + ("phase", "ms", "timing", "NP", "NL")
STAGE_COLUMNS = KEY_COLUMNS + ("phase", "stage", "calls", "ms", "timing")


def refuse_existing(directory: Path) -> None:
    """Raises ResultsError if any results file of ``directory`` exists (checked before the
    frames run, so a long run never ends in a refused write)."""
    present = [name for name in FILES if (directory / name).exists()]
    if present:
        raise ResultsError(f"{directory}: {present} exist; results are never overwritten, "
                           "choose another --results")


def _keys(context: dict[str, Any], result: FrameResult) -> dict[str, Any]:
    return {**context, "frame": result.index, "t": result.t}


def frame_rows(context: dict[str, Any], results: list[FrameResult]) -> pd.DataFrame:
    """The frames table (FRAME_COLUMNS): one row per frame x phase that the frame timed (a
    frame graph times no ``lc``, ``direct``, ``it`` or ``render`` apart: NaN, no row).
    ``context`` holds the KEY_COLUMNS other than frame and t."""
    rows = []
    for result in results:
        for phase in PHASES:
            if np.isnan(result.phases[phase]):
                continue
            timing = HOST_TIMING if phase in ("scene", "frame") else result.timing
            rows.append({**_keys(context, result), "phase": phase, "ms": result.phases[phase],
                         "timing": timing, "NP": result.counts.num_patches,
                         "NL": result.counts.num_links})
    return pd.DataFrame(rows, columns=list(FRAME_COLUMNS))


def stage_rows(context: dict[str, Any], results: list[FrameResult]) -> pd.DataFrame:
    """The stages table (STAGE_COLUMNS): one row per frame x stage."""
    rows = []
    for result in results:
        for stage, ms in result.stages.items():
            rows.append({**_keys(context, result), "phase": phase_of(stage), "stage": stage,
                         "calls": result.calls.get(stage), "ms": ms, "timing": result.timing})
    return pd.DataFrame(rows, columns=list(STAGE_COLUMNS))


def summarize(frames: pd.DataFrame, build_ms: float, warmup: int) -> dict[str, Any]:
    """Frame-rate summary of a frames table.

    Returns:
        frames, fps_median, fps_worst (slowest frame), frame_ms_median, frame_ms_worst, the median
        ms of every phase (``median_ms``), NP and NL ranges, build_ms and warm-up frames.
    Raises:
        ResultsError: the table has no ``frame`` rows.
    """
    totals = frames.loc[frames["phase"] == "frame", "ms"].to_numpy(dtype=np.float64)
    if totals.size == 0:
        raise ResultsError("no frame rows to summarise")
    medians = frames.groupby("phase", sort=False)["ms"].median()
    return {"frames": int(totals.size), "fps_median": float(1e3 / np.median(totals)),
            "fps_worst": float(1e3 / totals.max()), "frame_ms_median": float(np.median(totals)),
            "frame_ms_worst": float(totals.max()),
            "median_ms": {phase: float(medians[phase]) for phase in PHASES if phase in medians},
            "NP": [int(frames["NP"].min()), int(frames["NP"].max())],
            "NL": [int(frames["NL"].min()), int(frames["NL"].max())],
            "build_ms": float(build_ms), "warmup_frames": int(warmup)}


def context_of(run_id: str, scenario: Any, backend: str, device: str) -> dict[str, Any]:
    """The KEY_COLUMNS shared by every row of a run (an AnimatedScenario's configuration)."""
    c = scenario.config
    return {"run_id": run_id, "scenario": scenario.name, "backend": backend, "device": device,
            "bins": c.bins, "a_min": c.a_min, "a_min_label": format_amin(c.a_min),
            "method": c.method, "push_down": c.push_down, "bounces": scenario.bounces,
            "width": scenario.render.width, "height": scenario.render.height}


def write_results(directory: Path, manifest: dict[str, Any], summary: dict[str, Any],
                  frames: pd.DataFrame, stages: pd.DataFrame) -> list[Path]:
    """Writes FILES into ``directory`` atomically, refusing any that exists.

    Raises:
        ResultsError: a results file exists already.
    """
    refuse_existing(directory)
    document = {"schema_version": SCHEMA_VERSION, "manifest": manifest, "summary": summary,
                "frames": frames.to_dict(orient="records"),
                "stages": stages.to_dict(orient="records")}
    paths = [directory / name for name in FILES]
    write_atomic(paths[0], frames.to_csv(index=False), overwrite=False)
    write_atomic(paths[1], stages.to_csv(index=False), overwrite=False)
    write_atomic(paths[2], json.dumps(document, indent=1, default=_json_default), overwrite=False)
    return paths


def read_results(directory: Path) -> tuple[dict[str, Any], pd.DataFrame]:
    """The summary and the frames table of a results directory of ``linkbench animate``.

    Returns:
        (summary as ``summarize`` gives it, the frames table with FRAME_COLUMNS).
    Raises:
        ResultsError: no frames.json, unreadable JSON, another schema or missing columns,
            naming the file.
    """
    path = Path(directory) / "frames.json"
    try:
        document = load_json(path, "frames.json of linkbench animate", root=directory)
    except FileNotFoundError:
        raise ResultsError(f"{path}: missing; expected the --results directory of "
                           "linkbench animate") from None
    if not isinstance(document, dict) or document.get("schema_version") != SCHEMA_VERSION:
        found = document.get("schema_version") if isinstance(document, dict) else document
        raise ResultsError(f"{path}: schema_version: got {short(found)!r}, expected "
                           f"{SCHEMA_VERSION}")
    check(path, "", document, FRAMES_DOCUMENT)
    frames = pd.DataFrame(document["frames"])
    missing = [c for c in FRAME_COLUMNS if c not in frames.columns]
    if missing:
        raise ResultsError(f"{path}: frames: missing columns {missing}")
    _check_rates(path, document["summary"], document["frames"])
    return document["summary"], frames


def _check_rates(path: Path, summary: dict[str, Any], frames: list[dict[str, Any]]) -> None:
    """Frame rates finite and > 0, every frame's ms finite and > 0 (fps is 1000 / ms)."""
    for key in ("fps_median", "fps_worst"):
        if not math.isfinite(summary[key]) or summary[key] <= 0:
            raise ResultsError(f"{path}: summary.{key}: got {summary[key]!r}, expected a "
                               "finite rate > 0")
    for index, row in enumerate(frames):
        if not math.isfinite(row["ms"]) or row["ms"] <= 0:
            raise ResultsError(f"{path}: frames[{index}].ms: got {row['ms']!r}, expected a "
                               "finite time > 0")


def _json_default(value: Any) -> Any:
    if hasattr(value, "item"):
        return value.item()
    return str(value)
