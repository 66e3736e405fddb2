"""The scenes of a scenario: one (``scene:``) or several (``scenes:``, an axis of its points).

    scenes:                       # instead of scene:; every point runs on each scene
    - cornell_box                 # a shipped scene, or a scene file beside the scenario
    - {random: 256, seed: 1}      # framework.core.randomscene: 256 random faces, one light
    - furnished_room

A scene's name (``cornell_box``, ``random256-s1``) is part of its points' names and of every
summary row (columns ``scene`` and ``faces``), so that one run holds the sweep over scenes.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping

from framework.core.errors import ConfigError
from framework.core.randomscene import random_scene
from framework.core.scene import Scene, load_scene
from framework.core.yamlfile import key_text, short

MAX_RANDOM_FACES = 100_000
MAX_SCENES = 1_000
SHIPPED = Path(__file__).resolve().parents[2] / "scenarios"  # package data, not a module


def shipped_scenes() -> dict[str, Path]:
    """The scenes that ship with linkbench (``framework/scenarios/scenes/*.yaml``), by name."""
    return {path.stem: path for path in sorted((SHIPPED / "scenes").glob("*.yaml"))}


def load_named_scene(ref: str, path: Path) -> Scene:
    """The scene file ``ref`` beside the scenario ``path``, else the shipped scene of that
    bare name (``cornell_box``); a missing file is reported by ``load_scene``."""
    relative = path.parent / ref
    bare = len(Path(ref).parts) == 1 and Path(ref).suffix in ("", ".yaml")
    shipped = shipped_scenes().get(Path(ref).stem) if bare else None
    return load_scene(relative if relative.is_file() or shipped is None else shipped)


def _random(entry: Mapping[str, Any], source: str, key: str) -> tuple[str, Scene]:
    for name in entry:
        if name not in ("random", "seed"):
            raise ConfigError(source, f"{key}.{key_text(name)}", "unknown key",
                              "random (a face count) and seed")
    faces, seed = entry.get("random"), entry.get("seed", 0)
    for name, value, low, high in (("random", faces, 2, MAX_RANDOM_FACES),
                                   ("seed", seed, 0, 2 ** 32 - 1)):
        if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
            raise ConfigError(source, f"{key}.{name}", short(value),
                              f"an integer from {low} to {high}")
    return f"random{faces}-s{seed}", random_scene(seed, faces)


def _entry(entry: Any, path: Path, key: str) -> tuple[str, Scene]:
    if isinstance(entry, str) and entry:
        return Path(entry).stem, load_named_scene(entry, path)
    if isinstance(entry, Mapping):
        return _random(entry, str(path), key)
    raise ConfigError(path, key, short(entry), "a scene file, a shipped scene's name or "
                      "{random: FACES, seed: SEED}")


def scenario_scenes(raw: Mapping[str, Any], path: Path) -> dict[str, Scene]:
    """The scenes of a scenario's ``scenes:`` list, by name, in the file's order.

    Raises:
        ConfigError: not a non-empty list, a bad entry, two scenes of one name, or ``scene:``
            given too; naming the file and ``scenes[i]``.
    """
    entries = raw.get("scenes")
    if "scene" in raw:
        raise ConfigError(path, "scenes", "both scene and scenes", "one of them")
    if not isinstance(entries, list) or not 0 < len(entries) <= MAX_SCENES:
        raise ConfigError(path, "scenes", short(entries),
                          f"a list of 1 to {MAX_SCENES} scenes")
    scenes: dict[str, Scene] = {}
    for index, entry in enumerate(entries):
        name, scene = _entry(entry, path, f"scenes[{index}]")
        if name in scenes:
            raise ConfigError(path, f"scenes[{index}]", name, "scenes of distinct names")
        scenes[name] = scene
    return scenes


def scene_names(raw: Mapping[str, Any]) -> list[str]:
    """The scene names a scenario document's ``scenes:`` gives, without reading the scenes
    (a report of a run whose scene files moved); ``[""]`` for a scenario of one scene."""
    entries = raw.get("scenes")
    if not isinstance(entries, list):
        return [""]
    names = []
    for entry in entries:
        if isinstance(entry, Mapping):
            names.append(f"random{entry.get('random')}-s{entry.get('seed', 0)}")
        else:
            names.append(Path(str(entry)).stem)
    return names
