"""The fast path on CUDA (``StageGroup.LINK_CREATION``): the framework's own flow of link
creation over the backend's stages, with the oracle, bin search and recode's form factor
compiled by ``torch.compile``.

Eager torch runs each of these as tens of small kernels; compiled, each becomes a few fused
ones. Measured on one H200 (canonical box, 256 bins, A_min 1/1024): AR 18.8-22.5 ms staged,
10.3-10.7 ms fused; IV 23.7-29.6 ms and 14.6-16.1 ms; the same links, tree and recoded links.
Compiling (dynamic shapes) took 104 s for the first configuration and 8.4 s for the next method;
``prepare`` does it, so the harness times it as ``build``. Off on the CPU, where it was not
measured.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

import torch

from backends.torch import recode, refine
from backends.torch.patch import form_factor
from backends.torch.scene import Links, Recoded, TorchScene, Tree
from framework.core.stages import Backend, StageGroup
from framework.flow.pipeline import create_links, untimed


@dataclass(frozen=True)
class Kernels:
    """The three functions the fast path swaps in, compiled or not (same signatures as
    ``refine.oracle``, ``recode.bin_search`` and ``patch.form_factor``)."""

    oracle: Callable
    bin_search: Callable
    form_factor: Callable


EAGER = Kernels(refine.oracle, recode.bin_search, form_factor)


@functools.cache
def compiled_kernels() -> Kernels:
    """The kernels compiled once per process (dynamic shapes: queue lengths change per round);
    each compiles on its first call."""
    return Kernels(*(torch.compile(f, dynamic=True) for f in
                     (refine.oracle, recode.bin_search, form_factor)))


class KernelStages:
    """The stages of ``backend`` with the oracle, bin search and recode's form factor taken from
    ``kernels``; every other attribute is the backend's own. Its capabilities declare no fused
    group, so the framework's flow runs these stages one by one."""

    def __init__(self, backend: Backend, kernels: Kernels):
        self.backend = backend
        self.kernels = kernels
        self.capabilities = replace(backend.capabilities, fused=frozenset())

    def __getattr__(self, name: str) -> Any:
        if name == "backend":   # not set yet: no recursion through __getattr__
            raise AttributeError(name)
        return getattr(self.backend, name)

    def oracle(self, scene: TorchScene, queue: Links) -> refine.Decisions:
        return self.kernels.oracle(scene, queue)

    def bin_search(self, scene: TorchScene, links: Links) -> recode.Bins:
        return self.kernels.bin_search(scene, links)

    def recode_links(self, scene: TorchScene, tree: Tree, links: Links,
                     bins: recode.Bins) -> Recoded:
        return recode.recode_links(scene, tree, links, bins, self.kernels.form_factor)


def link_creation(stages: KernelStages, scene: TorchScene) -> tuple[Links, Tree, Recoded, int]:
    """All of link creation on ``scene``: ``framework.flow.pipeline.create_links`` over
    ``stages``, untimed.

    Returns:
        (final links, compact tree, recoded links (IV: reduced), rounds), as
        ``Backend.fused(LINK_CREATION)`` promises.

    Raises:
        RefinementDidNotEndError: (from the framework's flow) the queue was not empty after
            ``MAX_ROUNDS`` rounds.
    """
    done = create_links(stages, scene.geometry, untimed(stages), "staged", scene)
    return done.links, done.tree, done.recoded, done.counts.rounds


def fused(backend: Backend, group: StageGroup) -> Callable[..., Any] | None:
    """``f(scene) -> (links, tree, recoded, rounds)`` with the compiled kernels where
    ``backend``'s capabilities declare ``group`` (LINK_CREATION, on CUDA), else None."""
    if group not in backend.capabilities.fused:
        return None
    return functools.partial(link_creation, KernelStages(backend, compiled_kernels()))


def prepare(backend: Backend, scene: TorchScene) -> None:
    """Where the fast path is declared, compiles its kernels for ``scene`` by one fused link
    creation, and waits for it."""
    fast = fused(backend, StageGroup.LINK_CREATION)
    if fast is not None:
        fast(scene)
        backend.synchronize()
