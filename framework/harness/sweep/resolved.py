"""The resolved scenario a run measures, its digest, and what differs between two of them.

A run's manifest stores the resolved scenario (name, the scene's content digest, the memory
limit, every measure setting with its default filled in, and the planned points after the
command line's backend and device overrides) with a digest of it. A resume compares the
scenario it is given with the stored one and refuses any change (or, where asked, only adds
points), so that ``manifest.json`` always describes the data.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from typing import Any, Iterable

from framework.core.scene import Scene
from framework.harness.sweep.scenario import Point, Scenario


def _canonical(value: Any) -> str:
    return json.dumps(value, sort_keys=True, separators=(",", ":"), default=str)


def digest_of(value: Any) -> str:
    """sha256 (hex) of ``value``'s canonical JSON."""
    return hashlib.sha256(_canonical(value).encode()).hexdigest()


def scene_digest(scene: Scene) -> str:
    """Digest of a scene's content (faces, lights, camera), whatever file it came from."""
    content = {"faces": [dataclasses.asdict(f) for f in scene.faces],
               "lights": [dataclasses.asdict(light) for light in scene.lights],
               "camera": None if scene.camera is None else dataclasses.asdict(scene.camera)}
    return digest_of(content)


def point_label(point: Point) -> str:
    """``<config key> <backend selector> <device selector>``: one planned point."""
    return f"{point.key} {point.backend} {point.device}"


def resolved_scenario(scenario: Scenario, points: Iterable[Point]) -> dict[str, Any]:
    """What a run of ``scenario`` over ``points`` measures, as plain JSON values."""
    measure = dataclasses.asdict(scenario.measure)
    measure["modes"] = list(measure["modes"])
    scene = (digest_of({name: scene_digest(s) for name, s in scenario.scenes.items()})
             if scenario.scenes else scene_digest(scenario.scene))
    return {"name": scenario.name, "scene": scene,
            "memory_limit_gb": scenario.memory_limit_gb, "measure": measure,
            "points": sorted({point_label(p) for p in points})}


def differences(old: dict[str, Any], new: dict[str, Any]) -> list[str]:
    """What changed from ``old`` to ``new`` (resolved scenarios), one short phrase each."""
    changes = []
    for key in ("name", "scene", "memory_limit_gb"):
        if old.get(key) != new.get(key):
            what = "content changed" if key == "scene" else f"{old.get(key)!r} -> {new.get(key)!r}"
            changes.append(f"{key}: {what}")
    old_measure, new_measure = old.get("measure") or {}, new.get("measure") or {}
    for key in sorted(set(old_measure) | set(new_measure)):
        if old_measure.get(key) != new_measure.get(key):
            changes.append(f"measure.{key}: {old_measure.get(key)!r} -> {new_measure.get(key)!r}")
    added, removed = added_points(old, new), sorted(set(old.get("points", []))
                                                    - set(new.get("points", [])))
    if added:
        changes.append(f"points added: {', '.join(added)}")
    if removed:
        changes.append(f"points removed: {', '.join(removed)}")
    return changes


def added_points(old: dict[str, Any], new: dict[str, Any]) -> list[str]:
    """Planned points of ``new`` that ``old`` lacks."""
    return sorted(set(new.get("points", [])) - set(old.get("points", [])))


def only_points_added(old: dict[str, Any], new: dict[str, Any]) -> bool:
    """Whether ``new`` differs from ``old`` only by added points, or by added points and
    measure settings (which the new points record in their own files)."""
    same_base = all(old.get(k) == new.get(k) for k in ("name", "scene", "memory_limit_gb"))
    kept = set(old.get("points", [])) <= set(new.get("points", []))
    return same_base and kept and bool(added_points(old, new))
