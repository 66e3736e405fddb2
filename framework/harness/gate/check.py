"""The conformance gate of one installed backend, without a clone (``linkbench check``).

For every device of the backend, on the canonical box and on random scenes of fixed seeds, for
AR and IV with and without push-down, in every mode the backend's instance supports, link
creation is compared with the reference (link sets as sets, the compact tree exactly, recoded
links within float32 tolerances) and so is the light after ``BOUNCES`` bounces, in every light
storage the backend declares (``capabilities.storages``; a sparse light against the reference's
dense one). A third-party
backend's author runs the same gate as the project's own test suite
(``tests/test_conformance.py``, ``tests/test_light_conformance.py``, ``tests/test_fused.py``),
on a smaller set of cases.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable, Iterator
from dataclasses import dataclass

from framework.core.config import LinkConfig
from framework.core.errors import LinkbenchError
from framework.core.geometry import BinTables
from framework.core.randomscene import random_scene
from framework.core.registry import create_backend, get_backend, missing_stages, resolve_devices
from framework.core.scene import Scene, load_scene
from framework.core.stages import Backend
from framework.harness.gate.conformance import compare_light, compare_link_creation
from framework.harness.measure.runs import LightRun, light_run
from framework.harness.sweep.scenario import shipped_scenes

BOUNCES = 2
CONFIGS = (LinkConfig(16, 1 / 16, "ar"), LinkConfig(64, 1 / 64, "iv"),
           LinkConfig(64, 1 / 64, "ar", push_down=1), LinkConfig(16, 1 / 4, "iv", push_down=2))
QUICK_CONFIGS = CONFIGS[:2]
RANDOM_SEEDS = (1, 2)


@dataclass(frozen=True)
class CheckRow:
    """One case of the gate: ``ok``, and what failed (the first line of each note, or of the
    error the backend raised)."""

    device: str
    scene: str
    config: str
    mode: str
    ok: bool
    note: str = ""


def scenes(quick: bool = False) -> dict[str, Callable[[], Scene]]:
    """The check's scenes by name: the canonical box and random scenes of fixed seeds."""
    found = {"cornell_box": functools.partial(load_scene, shipped_scenes()["cornell_box"])}
    for seed in RANDOM_SEEDS[:1] if quick else RANDOM_SEEDS:
        found[f"random-{seed}"] = functools.partial(random_scene, seed, 8 + 4 * seed)
    return found


def modes(backend: Backend) -> list[str]:
    """``staged``, and ``fast`` where the backend's instance declares a fused group."""
    return ["staged", "fast"] if backend.capabilities.fused else ["staged"]


@functools.cache
def _reference(scene_name: str, config: LinkConfig, quick: bool) -> LightRun:
    return light_run(create_backend("reference", "cpu"), scenes(quick)[scene_name](),
                     config.dense(), BOUNCES)


def _first_line(text: str) -> str:
    return text.strip().splitlines()[0] if text.strip() else ""


def check_case(backend: Backend, scene_name: str, config: LinkConfig, mode: str,
               quick: bool = False) -> CheckRow:
    """One case against the reference; an error the backend raises is a failed case."""
    row = functools.partial(CheckRow, backend.device, scene_name, config.label(), mode)
    want = _reference(scene_name, config, quick)
    try:
        got = light_run(backend, scenes(quick)[scene_name](), config, BOUNCES, mode)
    except Exception as error:  # the gate reports any failure of the backend under test
        return row(False, f"{type(error).__name__}: {_first_line(str(error))}")
    links = compare_link_creation(got.host, want.host, BinTables.build(config).cosine_weight)
    light = compare_light(got.field, want.field)
    notes = [_first_line(n) for n in (*links.notes, *light.notes)]
    return row(links.ok and light.ok, "; ".join(notes[:2]))


def check_backend(name: str, devices: list[str] | None = None,
                  quick: bool = False) -> Iterator[CheckRow]:
    """Every case of the gate for backend ``name`` on ``devices`` (default: all present).

    Raises:
        LinkbenchError: the backend is unknown, fails to import, lacks stages, or a named device
            is absent (one line saying which).
    """
    cls = get_backend(name)
    missing = missing_stages(cls)
    if missing:
        raise LinkbenchError(f"backend {name!r} does not implement {len(missing)} stages: "
                             f"{', '.join(missing)}")
    infos = [d for wanted in (devices or ["all"]) for d in resolve_devices(cls, wanted)]
    if not infos:
        raise LinkbenchError(f"backend {name!r} finds no device on this machine")
    configs = QUICK_CONFIGS if quick else CONFIGS
    for info in infos:
        backend = create_backend(name, info.name)
        stored = [dataclasses.replace(config, storage=storage) for config in configs
                  for storage in sorted(backend.capabilities.storages)]
        for scene_name in scenes(quick):
            for config in stored:
                for mode in modes(backend):
                    yield check_case(backend, scene_name, config, mode, quick)
        backend.release_caches()
