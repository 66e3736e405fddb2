"""The test matrix comes from the backend registry, filtered by declared capabilities.

Fixtures:
    backend_device: (backend name, device name) over every installed backend and present
        device; unavailable backends appear as skips that state why.
    reference_result / box: cached reference results on the canonical box.
"""

from __future__ import annotations

import functools
from pathlib import Path

import pytest

from framework.core.registry import registry

ROOT = Path(__file__).resolve().parent.parent
CORNELL_BOX = ROOT / "scenarios" / "scenes" / "cornell_box.yaml"


def backend_device_params(include_reference: bool = True) -> list:
    params = []
    for name, entry in registry().items():
        if name == "reference" and not include_reference:
            continue
        if not entry.available:
            params.append(pytest.param((name, None), id=f"{name}-unavailable", marks=pytest.mark.skip(
                reason=f"backend {name} unavailable: {entry.error}")))
            continue
        devices = entry.devices()
        if not devices:
            params.append(pytest.param((name, None), id=f"{name}-nodevice", marks=pytest.mark.skip(
                reason=f"backend {name}: no device present")))
        params += [pytest.param((name, d.name), id=f"{name}-{d.name}") for d in devices]
    return params


def pytest_generate_tests(metafunc):
    if "backend_device" in metafunc.fixturenames:
        metafunc.parametrize("backend_device", backend_device_params())
    if "other_backend_device" in metafunc.fixturenames:
        metafunc.parametrize("other_backend_device", backend_device_params(False))


@pytest.fixture(autouse=True, scope="session")
def _reference_cache(tmp_path_factory):
    """The on-disk cache of reference results lives in the session's temporary directory, so
    the tests write nothing outside it and start from no cache."""
    patch = pytest.MonkeyPatch()
    patch.setenv("LINKBENCH_CACHE", str(tmp_path_factory.mktemp("reference-cache")))
    yield
    patch.undo()


@functools.cache
def cornell_box():
    from framework.core.scene import load_scene
    return load_scene(CORNELL_BOX)


@pytest.fixture
def box():
    return cornell_box()
