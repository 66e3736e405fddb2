"""Torch-specific checks beyond the conformance matrix: the float32 form factor where Lambert's
sum cancels, the IV ordering key, device validation, a scene without lights, and the fast
path's flow (eager kernels, on the CPU).

Skipped as a whole where torch is not installed.
"""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from backends.reference.patch import form_factor as reference_form_factor
from backends.torch import TorchBackend, fast, recode
from backends.torch.patch import form_factor
from backends.torch.reduce import order_key
from backends.torch.scene import Recoded
from framework.core.config import LinkConfig
from framework.core.errors import BackendUnavailableError
from framework.core.geometry import SceneGeometry
from framework.core.outputs import RecodedLinks
from framework.core.randomscene import random_scene
from framework.core.stages import StageGroup
from framework.flow.pipeline import select_fused
from framework.harness.conformance import HostLinkCreation
from framework.harness.runs import light_run, link_creation
from tests.conftest import cornell_box

CORNER_U = np.array([-1.0, 1.0, 1.0, -1.0])
CORNER_V = np.array([-1.0, -1.0, 1.0, 1.0])


def _dyadic(rng: np.random.Generator, shape: tuple[int, ...], scale: float) -> np.ndarray:
    """Random values on a 2^-12 grid, exact in float32, so both sides see the same geometry."""
    return np.round(rng.uniform(-scale, scale, shape) * 4096.0) / 4096.0


def _grazing_quads(count: int, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Sender quads (centre d, half sides du, dv; (count, 3) each, receiver at the origin with
    normal z) that reach just above the receiver's horizon: one corner or edge at heights of
    0 to 2^-10 m, the rest below."""
    rng = np.random.default_rng(seed)
    d = _dyadic(rng, (count, 3), 0.5)
    du = _dyadic(rng, (count, 3), 0.05)
    dv = _dyadic(rng, (count, 3), 0.05)
    corner_z = d[:, 2:3] + CORNER_U * du[:, 2:3] + CORNER_V * dv[:, 2:3]
    lift = np.round(rng.uniform(0.0, 1.0, (count, 1)) * 4.0) / 4096.0
    d[:, 2] += (lift - corner_z.max(axis=1, keepdims=True))[:, 0]
    return d, du, dv


def test_form_factor_keeps_precision_at_the_horizon():
    d, du, dv = _grazing_quads(4000, seed=7)
    corners = (d[:, None] + CORNER_U[None, :, None] * du[:, None]
               + CORNER_V[None, :, None] * dv[:, None])
    origin = np.zeros_like(d)
    normal = np.tile([0.0, 0.0, 1.0], (d.shape[0], 1))
    want = reference_form_factor(corners, origin, normal)
    def as_vec(x):
        return tuple(torch.tensor(x[:, k], dtype=torch.float32) for k in range(3))
    got = form_factor(as_vec(d), as_vec(du), as_vec(dv)).double().numpy()
    assert np.count_nonzero(want) > 1000
    np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-12)


def test_order_key_orders_by_distance_then_sender():
    dist2 = torch.tensor([0.25, 0.25, 1e-6, 4.0, 0.0], dtype=torch.float32)
    sender = torch.tensor([7, 3, 9, 1, 5], dtype=torch.int64)
    empty = torch.zeros(5)
    recoded = Recoded(src=sender, dst=sender, kind=sender.to(torch.int8), weight=empty,
                      dist=dist2.sqrt(), dist2=dist2, sender=sender)
    order = torch.argsort(order_key(recoded)).tolist()
    assert order == [4, 2, 1, 0, 3]


def test_absent_device_is_an_error_naming_the_present_ones():
    with pytest.raises(BackendUnavailableError, match="present: \\['cpu'"):
        TorchBackend("cuda:99")


def test_capabilities_are_declared_honestly():
    """The CPU instance declares no fused group, so no flow reaches the compiled kernels."""
    backend = TorchBackend("cpu")
    caps = backend.capabilities
    assert caps.float64 is False and caps.atomics is True and not caps.fused
    assert backend.fused(StageGroup.LINK_CREATION) is None
    assert select_fused(backend, "fast", StageGroup.LINK_CREATION) is None


def test_scene_without_lights_has_no_direct_light():
    backend = TorchBackend("cpu")
    run = light_run(backend, random_scene(4, with_light=False), LinkConfig(16, 1 / 16, "ar"), 1)
    assert run.field.direct.shape[0] == run.host.tree.num_patches
    assert not np.any(run.field.direct)
    assert not np.any(run.field.exitant)


def _sorted_recoded(recoded: RecodedLinks) -> np.ndarray:
    """The recoded links as (NL, 5) float64 rows in lexicographic order."""
    rows = np.stack([recoded.src, recoded.dst, recoded.kind, recoded.weight, recoded.dist], 1)
    return rows[np.lexsort(rows.T[::-1])]


def _assert_same_link_creation(got: HostLinkCreation, want: HostLinkCreation) -> None:
    assert got.links.as_set() == want.links.as_set()
    assert len(got.links) == len(want.links)
    for name in ("key", "level", "parent", "first_child"):
        np.testing.assert_array_equal(getattr(got.tree, name), getattr(want.tree, name), name)
    np.testing.assert_array_equal(_sorted_recoded(got.recoded), _sorted_recoded(want.recoded))


def _counting(kernels: fast.Kernels, calls: dict[str, int]) -> fast.Kernels:
    """``kernels`` that count their calls in ``calls``, by kernel name."""
    def counted(name):
        def call(*args):
            calls[name] = calls.get(name, 0) + 1
            return getattr(kernels, name)(*args)
        return call
    return fast.Kernels(*(counted(name) for name in ("oracle", "bin_search", "form_factor")))


@pytest.mark.parametrize("config", [LinkConfig(64, 1 / 64, "iv"), LinkConfig(64, 1 / 16, "ar", 1)],
                         ids=["iv", "ar-push-down"])
def test_fast_path_flow_matches_the_staged_pipeline(config):
    """The fast path with the eager kernels (compiling is for CUDA) gives exactly the staged
    result, calling its kernels from the framework's flow: the oracle once per round, the bin
    search once, the form factor once per CPU block of links. The backend declares the fast
    path as it does on CUDA, so the stages must not declare it again."""
    backend = TorchBackend("cpu")
    scene = cornell_box()
    staged_run, staged = link_creation(backend, scene, config)
    backend.capabilities = TorchBackend.cuda_capabilities
    uploaded = backend.upload(SceneGeometry.build(scene, config))
    calls: dict[str, int] = {}
    links, tree, recoded, rounds = fast.link_creation(
        fast.KernelStages(backend, _counting(fast.EAGER, calls)), uploaded)
    got = HostLinkCreation(backend.links_to_host(links), backend.tree_to_host(tree),
                           backend.recoded_to_host(recoded))
    _assert_same_link_creation(got, staged)
    assert rounds == staged_run.counts.rounds
    before = staged_run.counts.num_links_before_reduction
    assert calls == {"oracle": rounds, "bin_search": 1,
                     "form_factor": -(-before // recode.CPU_BLOCK)}
