"""Every backend against the reference on larger random scenes (20 or more faces) at 256 bins.

With 20-24 random faces at A_min 1/256 there are 65k-240k final links; a float32 bin search puts
one or two of them in the neighbouring bin (a near-tie of the sector or band boundary), which the
smaller scenes of tests/test_conformance.py do not reach. Link sets are compared as sets and the
recoded bins and kinds exactly, with the tolerances of framework.harness.gate.conformance.
"""

from __future__ import annotations

import functools

import pytest

from framework.core.config import LinkConfig
from framework.core.geometry import BinTables
from framework.core.randomscene import random_scene
from framework.harness.gate.conformance import compare_link_creation
from framework.harness.measure.runs import host_link_creation

#: (seed, faces, method): scenes whose float32 bin search had near-ties (AR) and one IV scene.
SCENES = [(1, 24, "ar"), (2, 20, "ar"), (2, 24, "ar"), (1, 20, "iv")]
BINS, A_MIN = 256, 1 / 256


def _scene(seed: int, faces: int):
    return random_scene(seed, num_faces=faces)


@functools.cache
def reference(seed: int, faces: int, method: str):
    return host_link_creation("reference", "cpu", _scene(seed, faces),
                              LinkConfig(BINS, A_MIN, method))[1]


@pytest.mark.parametrize("seed, faces, method", SCENES,
                         ids=[f"seed{s}-{f}faces-{m}" for s, f, m in SCENES])
def test_large_random_scene_matches_reference(other_backend_device, seed, faces, method):
    name, device = other_backend_device
    config = LinkConfig(BINS, A_MIN, method)
    _, got = host_link_creation(name, device, _scene(seed, faces), config)
    want = reference(seed, faces, method)
    result = compare_link_creation(got, want, BinTables.build(config).cosine_weight)
    assert result.ok, str(result)
    assert result.mismatched_links == 0, str(result)
