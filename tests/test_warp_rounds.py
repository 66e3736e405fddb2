"""The Warp backend's block kernels.

The two forms of a planned refinement round (``LINKBENCH_WARP_ROUNDS``): the one-pass round
(``backends/warp/kernels/rounds.py``: oracle, block scan and refine in one kernel, one atomic
per block) against the three-pass one (oracle, scan, refine), on every Warp device present.
Then, on the CPU once more with Warp's CPU blocks on (in a child process, since that is a
process-wide setting), the rounds with blocks of ``ROUND_BLOCK`` lanes that scan and claim their
ranges as on a GPU, and the light of ``kernels/per_patch.py`` (direct light, init and local)
with ``PATCH_LANES`` lanes per patch against the reference. Link lists are compared as sets:
across blocks the order is the order of their claims.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

wp = pytest.importorskip("warp")

from backends.warp import WarpBackend
from backends.warp.fast_plan import ROUNDS, round_form
from framework.core.config import LinkConfig
from framework.core.errors import ConfigError
from framework.core.randomscene import random_scene
from framework.core.stages import StageGroup
from framework.harness.gate.conformance import compare_link_creation
from framework.harness.measure.runs import link_creation
from tests.conftest import cornell_box
from tests.devices import usable

ROOT = Path(__file__).resolve().parents[1]
DEVICES = usable(WarpBackend)
CASES = [("box", LinkConfig(64, 1 / 64, "ar")), ("box", LinkConfig(64, 1 / 64, "iv", push_down=1)),
         (7, LinkConfig(64, 1 / 64, "ar")), (12, LinkConfig(16, 1 / 16, "iv"))]


def _scene(key):
    return cornell_box() if key == "box" else random_scene(key, 10)


def check_forms_agree(device: str) -> None:
    """Fast link creation in each round form (a plan's replay: the first call plans from a
    staged run) equals the staged one (as sets), every case."""
    for key, config in CASES:
        scene = _scene(key)
        _, staged = link_creation(WarpBackend(device), scene, config, "staged")
        outer = os.environ.get(ROUNDS.variable)
        for form in ROUNDS.choices:
            os.environ[ROUNDS.variable] = form
            try:
                backend = WarpBackend(device)
                assert round_form(device) == form
                link_creation(backend, scene, config, "fast")  # the staged run that plans
                _, fast = link_creation(backend, scene, config, "fast")
                assert backend.fused(StageGroup.LINK_CREATION).replays == 1
            finally:
                if outer is None:
                    del os.environ[ROUNDS.variable]
                else:
                    os.environ[ROUNDS.variable] = outer
            result = compare_link_creation(fast, staged)
            assert result.ok and result.mismatched_links == 0, f"{key} {config} {form}: {result}"


@pytest.mark.parametrize("device", DEVICES)
def test_one_pass_and_three_pass_rounds_give_the_staged_links(device):
    check_forms_agree(device)


def check_per_patch_light() -> None:
    """Warp's light on the CPU (direct, init and 3 bounces) against the reference, on the light
    conformance cases; asserts that a block has PATCH_LANES lanes there."""
    from backends.warp.kernels.per_patch import PATCH_LANES, patch_lanes
    from tests.test_light_conformance import CASES as LIGHT_CASES
    from tests.test_light_conformance import check_light

    assert patch_lanes(wp.get_device("cpu")) == PATCH_LANES
    for key, config in LIGHT_CASES:
        result = check_light(("warp", "cpu"), key, config)
        assert result.ok, f"{key} {config}: {result}"


@pytest.mark.slow
def test_block_kernels_with_cpu_blocks_of_many_lanes():
    if not hasattr(wp.config, "enable_cpu_blocks"):
        pytest.skip(f"Warp {wp.__version__} runs one lane per CPU block (no enable_cpu_blocks)")
    code = ("import warp as wp; wp.config.enable_cpu_blocks = True; wp.config.quiet = True\n"
            "from tests.test_warp_rounds import check_forms_agree, check_per_patch_light\n"
            "check_per_patch_light(); check_forms_agree('cpu')\n")
    path = [str(ROOT), *filter(None, [os.environ.get("PYTHONPATH")])]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(path)}  # Warp may come from there
    done = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True,
                          text=True, timeout=900)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]


def test_the_round_form_is_chosen_per_device_kind_and_checked(monkeypatch):
    monkeypatch.delenv(ROUNDS.variable, raising=False)
    assert round_form("cpu") == ROUNDS.defaults["cpu"]
    monkeypatch.setenv(ROUNDS.variable, "three-pass")
    assert round_form("cpu") == "three-pass"
    monkeypatch.setenv(ROUNDS.variable, "two-pass")
    expected = "LINKBENCH_WARP_ROUNDS: got 'two-pass', expected one-pass or three-pass"
    with pytest.raises(ConfigError, match=expected):
        round_form("cpu")
