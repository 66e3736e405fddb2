"""The two forms of Warp's form factor (``LINKBENCH_WARP_FORM_FACTOR``): float64 throughout, and
mixed (the clipping and the edge terms' products in float64, their square roots, atan2 and
divisions in float32, float64 again where the terms cancel). On every Warp device, each form's
link creation passes the conformance check against the reference, and the two forms' weights
agree within MIXED_RTOL, on the canonical box and on random scenes."""

from __future__ import annotations

import numpy as np
import pytest

wp = pytest.importorskip("warp")

from backends.reference import ReferenceBackend
from backends.warp import WarpBackend
from backends.warp.patch import FORM_FACTOR
from framework.core.config import LinkConfig
from framework.core.errors import ConfigError
from framework.core.randomscene import random_scene
from framework.harness.conformance import compare_link_creation
from framework.harness.runs import link_creation
from tests.conftest import cornell_box

DEVICES = [d.name for d in WarpBackend.devices()]
CASES = [("box", LinkConfig(64, 1 / 256, "ar")), ("box", LinkConfig(64, 1 / 64, "iv")),
         (3, LinkConfig(64, 1 / 64, "ar")), (7, LinkConfig(64, 1 / 64, "ar")),
         (12, LinkConfig(16, 1 / 16, "iv"))]
#: Largest relative difference of a weight between the forms: an edge term's float32 part is
#: good to a few ulp, and a sum whose terms cancel by more than CANCEL is taken in float64.
MIXED_RTOL = 5e-5


def _weights(device: str, scene, config, form: str, monkeypatch) -> tuple:
    monkeypatch.setenv(FORM_FACTOR.variable, form)
    _, creation = link_creation(WarpBackend(device), scene, config, "staged")
    return creation, np.asarray(creation.recoded.weight)


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("key, config", CASES, ids=[f"{k}-{c.method}-{c.bins}" for k, c in CASES])
def test_mixed_and_float64_form_factors_pass_and_agree(device, key, config, monkeypatch):
    scene = cornell_box() if key == "box" else random_scene(key, 10)
    _, want = link_creation(ReferenceBackend("cpu"), scene, config, "staged")
    full, full_weights = _weights(device, scene, config, "float64", monkeypatch)
    mixed, mixed_weights = _weights(device, scene, config, "mixed", monkeypatch)
    for form, got in (("float64", full), ("mixed", mixed)):
        result = compare_link_creation(got, want)
        assert result.ok, f"{form}: {result}"
    order = [np.lexsort((np.asarray(c.recoded.dst), np.asarray(c.recoded.src))) for c in (full, mixed)]
    relative = (np.abs(mixed_weights[order[1]] - full_weights[order[0]])
                / np.abs(full_weights[order[0]]).clip(min=1e-30))
    assert relative.max() <= MIXED_RTOL, relative.max()


def test_the_form_factor_form_is_checked(monkeypatch):
    monkeypatch.setenv(FORM_FACTOR.variable, "half")
    with pytest.raises(ConfigError, match="LINKBENCH_WARP_FORM_FACTOR: got 'half'"):
        FORM_FACTOR.value("cpu")
