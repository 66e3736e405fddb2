"""The Torch backend's Triton kernels (``backends/torch/kernels``) against its eager code, run
by Triton's interpreter on CPU tensors in a child process (the interpreter is chosen when
``TRITON_INTERPRET=1`` is set before Triton is imported): the oracle's decisions and child
counts equal, bit for bit, with and without a device-side count; the planned link creation
with every kernel on (oracle, refine, marks, topology, bin search, recode, and the IV
reduction before the recode of its kept links) equal to the staged eager one; marks, compact
tree, push-down and reduction equal to the planned tensor ops slot for slot.
The bin search and recode kernel alone: ``test_torch_triton_recode``.

On CUDA the conformance tests run the kernels themselves. Skipped where Triton is absent.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from framework.core.stages import StageGroup

pytest.importorskip("torch")
pytest.importorskip("triton", reason="Triton not installed")

ROOT = Path(__file__).resolve().parents[1]
CASES = (("box", 64, 1 / 64, "ar", 0), ("box", 64, 1 / 64, "iv", 0), (11, 64, 1 / 64, "ar", 0),
         (5, 16, 1 / 16, "iv", 0), ("box", 16, 1 / 64, "ar", 2))


def _case(scene, bins: int, a_min: float, method: str, push_down: int = 0):
    """(backend, uploaded scene, staged link creation) of one case."""
    from backends.torch import TorchBackend
    from framework.core.config import LinkConfig
    from framework.core.geometry import SceneGeometry
    from framework.core.randomscene import random_scene
    from framework.flow.pipeline import create_links, untimed
    from tests.conftest import cornell_box

    backend = TorchBackend("cpu")
    source = cornell_box() if scene == "box" else random_scene(scene, 10)
    geometry = SceneGeometry.build(source, LinkConfig(bins, a_min, method, push_down=push_down))
    creation = create_links(backend, geometry, untimed(backend), "staged")
    return backend, creation.scene, creation


def _check_oracle(scene, creation) -> str:
    import torch

    from backends.torch import refine
    from backends.torch.scene import Links, initial_links

    links, roots = creation.links, initial_links(scene)
    queue = Links.of(torch.cat([roots.sender, links.sender]),
                     torch.cat([roots.receiver, links.receiver]))
    want = refine.oracle(scene, queue)
    count = torch.tensor(queue.sender.shape[0] // 2)
    padded = refine.oracle(scene, queue, count)
    got = refine._oracle_kernel(scene, queue, None)
    got_padded = refine._oracle_kernel(scene, queue, count)
    assert torch.equal(got.decision, want.decision), "oracle decisions differ"
    assert torch.equal(got.count, want.count), "oracle child counts differ"
    assert torch.equal(got_padded.decision, padded.decision), "padded decisions differ"
    assert int((got_padded.decision[count:] != refine.CULL).sum()) == 0
    return f"oracle {queue.sender.shape[0]} links equal"


def _check_planned(case) -> str:
    """The planned link creation with every kernel on (as on CUDA) against the staged eager
    one: link sets, tree and recoded bins equal, weights within the form factor's rounding."""
    import numpy as np

    from backends.torch import kernels
    from framework.core.config import LinkConfig
    from framework.core.randomscene import random_scene
    from framework.harness.measure.runs import link_creation
    from tests.conftest import cornell_box

    scene, bins, a_min, method, push_down = case
    source = cornell_box() if scene == "box" else random_scene(scene, 10)
    config = LinkConfig(bins, a_min, method, push_down=push_down)
    backend = _case(*case)[0]
    _, staged = link_creation(backend, source, config, "staged")
    enabled, kernels.enabled = kernels.enabled, lambda device: True
    try:
        for _ in range(2):   # the observation, then a replay of the plan
            _, fast = link_creation(backend, source, config, "fast")
    finally:
        kernels.enabled = enabled
    path = backend.fused_paths[StageGroup.LINK_CREATION]
    assert path.replays == 1, "the second call did not replay the plan"
    assert fast.links.as_set() == staged.links.as_set(), "planned links differ"
    assert np.array_equal(fast.tree.key, staged.tree.key), "planned tree differs"
    order = np.lexsort((fast.recoded.dst, fast.recoded.src))
    want = np.lexsort((staged.recoded.dst, staged.recoded.src))
    assert np.array_equal(fast.recoded.src[order], staged.recoded.src[want])
    assert np.array_equal(fast.recoded.dst[order], staged.recoded.dst[want])
    error = np.abs(fast.recoded.weight[order] - staged.recoded.weight[want]).max()
    return f"planned {len(staged.links)} links equal, weights within {error:.1e}"


def _both(fn, *args):
    """``fn(*args)`` with the kernels off, then on."""
    from backends.torch import kernels

    enabled = kernels.enabled
    try:
        kernels.enabled = lambda device: False
        eager = fn(*args)
        kernels.enabled = lambda device: True
        return eager, fn(*args)
    finally:
        kernels.enabled = enabled


def _check_compact(scene, creation) -> str:
    """Marks, compact tree, push-down and IV reduction of the planned link creation, kernels
    against tensor ops, every slot (spare slots and overflowing capacities included): a padded
    link list (the last 3 slots past the count), the tree in NP - 2 and NP + 5 slots, a
    push-down round into 4 and 1 slots a link, the reduction's bins, keys and minima (the
    last 7 links past the count, and the bins past NP x n/2 - 5 spare), its kept indices in
    half and twice the links' number of slots."""
    import torch

    from backends.torch.fast_compact import planned_marks, planned_push_down, planned_tree
    from backends.torch.fast_reduce import planned_keep, planned_minimum
    from backends.torch.scene import Links

    links = creation.links
    padded = Links.of(torch.cat([links.sender, links.sender[:3]]),
                      torch.cat([links.receiver, links.receiver[:3]]))
    count = torch.tensor(links.sender.shape[0])
    eager, kernel = _both(planned_marks, scene, padded, count)
    assert torch.equal(eager, kernel), "marks differ"
    patches = int(eager.sum())
    for capacity in (patches - 2, patches + 5):   # the last, with room, for the push-down
        (tree_e, np_e, walk_e), (tree_k, np_k, walk_k) = _both(planned_tree, scene, eager,
                                                               capacity)
        for name in ("compact", "key", "level", "parent", "first_child"):
            assert torch.equal(getattr(tree_e, name), getattr(tree_k, name)), f"tree {name}"
        assert int(np_e) == int(np_k) == patches and torch.equal(walk_e, walk_k), "NP, walk"
    pushes = 4 * links.sender.shape[0]
    for capacity in (pushes, links.sender.shape[0]):
        (pushed_e, total_e), (pushed_k, total_k) = _both(planned_push_down, tree_e, padded,
                                                         count, capacity)
        assert int(total_e) == int(total_k), "pushed totals differ"
        assert torch.equal(pushed_e.sender, pushed_k.sender), "pushed senders differ"
        assert torch.equal(pushed_e.receiver, pushed_k.receiver), "pushed receivers differ"
    short = torch.tensor(links.sender.shape[0] - 7)
    bins = patches * scene.front_bins - 5
    eager, kernel = _both(planned_minimum, scene, creation.tree, links, short, bins)
    for name, got, want in zip(("dst", "key", "minimum"), kernel, eager):
        assert torch.equal(got, want), f"reduction {name} differs"
    for capacity in (links.sender.shape[0] // 2, 2 * links.sender.shape[0]):
        (kept_e, total_e), (kept_k, total_k) = _both(planned_keep, *eager, short, capacity)
        assert int(total_e) == int(total_k), "kept totals differ"
        assert torch.equal(kept_e, kept_k), "kept indices differ"
    return f"compact tree of {patches} patches, push-down and {int(total_e)} kept links equal"


def _close(want, got) -> float:
    """The largest difference of ``got`` from ``want`` over ``want``'s largest magnitude."""
    return float((want - got).abs().max()) / max(float(want.abs().max()), 1e-30)


def _check_walk(backend, creation) -> str:
    """One AR bounce's steps, the kernels against the eager code: gather (all links, and the
    links below a device-side count), push and pull on the level lists as they are and padded
    by repeating each level's first entry (as the light pool's room pads them), local. Push
    is exact; sums in another order (atomic gathers, the bins of local, the means of pull)
    agree within 1e-6 of the largest value."""
    import dataclasses

    import torch

    from backends.torch import light

    scene, tree, recoded = creation.scene, creation.tree, creation.recoded
    state = backend.init_light(scene, tree, backend.direct_light(scene, tree))
    worst = []

    def gathered(links=recoded, count=None):
        return light.gather_into(scene, links, state, torch.empty_like(state.incident), None,
                                 count).incident
    eager, kernel = _both(gathered)
    worst.append(_close(eager, kernel))
    short = recoded.weight.shape[0] - 5
    cut = dataclasses.replace(recoded, **{n: getattr(recoded, n)[:short] for n in recoded.COLUMNS})
    eager, kernel = _both(lambda: gathered(cut) if not _on() else gathered(recoded,
                                                                           torch.tensor(short)))
    worst.append(_close(eager, kernel))
    state = dataclasses.replace(state, incident=eager)
    walk = state.hierarchy
    padded = dataclasses.replace(
        walk, parents=tuple(torch.cat([p, p[:1], p[:1]]) for p in walk.parents),
        children=tuple(torch.cat([c, c[:1], c[:1]]) for c in walk.children))
    for hierarchy in (walk, padded):
        def walked(hierarchy=hierarchy):
            copy = dataclasses.replace(state, hierarchy=hierarchy,
                                       incident=state.incident.clone(),
                                       exitant=state.exitant.clone())
            light.push(scene, tree, copy)
            pushed = copy.incident.clone()
            light.local(scene, tree, copy, state.direct)
            local = copy.exitant.clone()
            light.pull(scene, tree, copy)
            return pushed, local, copy.incident, copy.exitant
        eager, kernel = _both(walked)
        assert torch.equal(eager[0], kernel[0]), "pushed Lin differs"
        worst += [_close(want, got) for want, got in zip(eager[1:], kernel[1:])]
    assert max(worst) < 1e-6, f"light differs by {max(worst):.1e} of its largest value"
    return f"bounce of {len(walk.parents)} levels equal, sums within {max(worst):.1e}"


def _on() -> bool:
    from backends.torch import kernels

    return kernels.enabled(None)


def _check() -> None:
    """Runs in the child process (interpreter on)."""
    for case in CASES:
        _, scene, creation = _case(*case)
        ar = case[3:] == ("ar", 0)
        print(case, _check_oracle(scene, creation), _check_planned(case),
              _check_compact(scene, creation) if ar else "",
              _check_walk(_case(*case)[0], creation) if ar else "")


def interpreted(module: str) -> str:
    """The output of ``module._check()`` run in a child process with Triton's interpreter on
    (the test fails with the child's output if it fails)."""
    env = {**os.environ, "TRITON_INTERPRET": "1", "PYTHONPATH": str(ROOT)}
    run = subprocess.run([sys.executable, "-W", "ignore", "-c",
                          f"from {module} import _check; _check()"],
                         cwd=ROOT, env=env, capture_output=True, text=True, timeout=900)
    assert run.returncode == 0, run.stdout[-2000:] + run.stderr[-4000:]
    return run.stdout


@pytest.mark.slow
def test_triton_kernels_equal_the_eager_code_in_the_interpreter():
    out = interpreted("tests.test_torch_triton")
    ar = sum(case[3:] == ("ar", 0) for case in CASES)
    assert out.count("equal") == 2 * len(CASES) + 2 * ar, out


def test_the_kernels_are_off_on_the_cpu_and_switched_by_the_environment(monkeypatch):
    import torch

    from backends.torch import kernels
    from framework.core.errors import ConfigError

    monkeypatch.setenv(kernels.VARIABLE, "1")
    assert not kernels.enabled(torch.device("cpu"))
    assert kernels.status(torch.device("cpu")) == "eager tensor ops"
    assert kernels.enabled(torch.device("cuda"))
    assert kernels.status(torch.device("cuda")).startswith("Triton ")
    monkeypatch.setenv(kernels.VARIABLE, "0")
    assert not kernels.enabled(torch.device("cuda"))
    assert "Triton kernels off by LINKBENCH_TORCH_TRITON=0" in kernels.status(torch.device("cuda"))
    monkeypatch.delenv(kernels.VARIABLE)
    assert kernels.wanted() == (kernels.DEFAULT == "1")
    monkeypatch.setenv(kernels.VARIABLE, "yes")
    with pytest.raises(ConfigError, match="LINKBENCH_TORCH_TRITON: got 'yes', expected 0 or 1"):
        kernels.wanted()
