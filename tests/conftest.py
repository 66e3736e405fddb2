"""The test matrix comes from the backend registry, filtered by declared capabilities.

Fixtures:
    backend_device: (backend name, device name) over every installed backend and present
        device; unavailable backends, and devices whose probe failed, appear as skips that
        state why.
    reference_result / box: cached reference results on the canonical box.
"""

from __future__ import annotations

import functools
from pathlib import Path

import pytest

from framework.core import probe
from framework.core.registry import registry
from framework.core.stages import target_label

ROOT = Path(__file__).resolve().parent.parent
CORNELL_BOX = ROOT / "scenarios" / "scenes" / "cornell_box.yaml"


def backend_device_params(include_reference: bool = True) -> list:
    """(backend, device) params over the registry: one per present device; a backend that is
    not installed, has no device, or a device whose probe failed (``framework.core.probe``) is
    a skip that says why (the device's param keeps its id, so the skip names it)."""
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
        params += [_device_param(entry.cls, name, d.name) for d in devices]
    return params


def _device_param(cls, name: str, device: str):
    """The param of one device: a skip naming the cause where its probe failed."""
    cause = probe.failure(cls, device)
    if cause is None:
        return pytest.param((name, device), id=f"{name}-{device}")
    return pytest.param((name, device), id=f"{name}-{device}", marks=pytest.mark.skip(
        reason=f"{target_label(name, device)} cannot be used: {cause}"))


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
