"""The fast path on CUDA (``StageGroup.LINK_CREATION``): the stages of link creation in the
framework's order, with the oracle, bin search and form factor compiled by ``torch.compile``.

Eager torch runs each of these as tens of small kernels; compiled, each becomes a few fused
ones. Measured on one H200 (canonical box, 256 bins, A_min 1/1024): AR 18.8-22.5 ms staged,
10.3-10.7 ms fused; IV 23.7-29.6 ms and 14.6-16.1 ms; the same links, tree and recoded links.
Compiling (dynamic shapes) took 104 s for the first configuration and 8.4 s for the next method;
``TorchBackend.prepare`` does it, so the harness times it as ``build``. Off on the CPU, where it
was not measured.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass

import torch

from backends.torch import formfactor, linkgen, recode
from backends.torch.scene import TorchScene
from framework.flow.pipeline import MAX_ROUNDS, RefinementDidNotEndError


@dataclass(frozen=True)
class Kernels:
    """The three stage functions the fast path calls, compiled or not (same signatures as
    ``linkgen.oracle``, ``recode.bin_search`` and ``formfactor.form_factor``)."""

    oracle: Callable
    bin_search: Callable
    form_factor: Callable


EAGER = Kernels(linkgen.oracle, recode.bin_search, formfactor.form_factor)


@functools.cache
def compiled_kernels() -> Kernels:
    """The kernels compiled once per process (dynamic shapes: queue lengths change per round);
    each compiles on its first call."""
    return Kernels(*(torch.compile(f, dynamic=True) for f in
                     (linkgen.oracle, recode.bin_search, formfactor.form_factor)))


def _refine_all(scene: TorchScene, kernels: Kernels) -> tuple[linkgen.Links, int]:
    """oracle -> scan -> refine until the queue is empty; returns (final links, rounds).

    Raises:
        RefinementDidNotEndError: the queue was not empty after MAX_ROUNDS rounds.
    """
    queue, links = linkgen.initial_links(scene), None
    for rounds in range(1, MAX_ROUNDS + 1):
        decisions = kernels.oracle(scene, queue)
        scanned = linkgen.scan(decisions)
        queue, links = linkgen.refine(scene, queue, decisions, scanned, links)
        if scanned.num_children == 0:
            return links, rounds
    raise RefinementDidNotEndError(f"torch: queue not empty after {MAX_ROUNDS} rounds")


def link_creation(kernels: Kernels, scene: TorchScene) -> tuple:
    """All of link creation on ``scene`` with ``kernels``.

    Returns:
        (final links, compact tree, recoded links (IV: reduced), rounds), as the staged
        pipeline's.
    """
    links, rounds = _refine_all(scene, kernels)
    tree = linkgen.compute_topology(scene, linkgen.mark_used_patches(scene, links))
    for _ in range(scene.geometry.config.push_down):
        links = linkgen.push_down(scene, tree, links)
    bins = kernels.bin_search(scene, links)
    recoded = recode.recode_links(scene, tree, links, bins, kernels.form_factor)
    if scene.method == "iv":
        minimum = recode.write_minimum(scene, tree, recoded)
        recoded = recode.compact_links(recoded, recode.mark_longer_links(recoded, minimum))
    return links, tree, recoded, rounds
