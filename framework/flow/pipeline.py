"""The algorithm's flow, owned by the framework: stages in the paper's order, each timed.

``create_links`` is the link-creation half (ALGORITHM.md section 4), ``transport`` the light half
(sections 5-6). Modes:

- ``staged``: every stage is called and timed on its own (Table 2).
- ``refinement``: a declared fused LINK_REFINEMENT replaces oracle -> scan -> refine (one
  ``link_refinement`` row); every later stage is staged, so its rows stay comparable.
- ``fast``: the backend's fused paths replace every group it declares, timed as one row each.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any, Literal

from framework.core.config import LinkConfig
from framework.core.geometry import SceneGeometry
from framework.core.outputs import LinkCounts, bins_megabytes
from framework.core.stages import Backend, Stage, StageGroup
from framework.core.timing import StageTimer
from framework.flow.roots import num_root_pairs, root_chunks

Mode = Literal["staged", "refinement", "fast"]
MODES: tuple[str, ...] = ("staged", "refinement", "fast")
# The groups each mode lets a backend fuse (where its capabilities declare them).
FUSED_IN_MODE: dict[str, frozenset[StageGroup]] = {
    "staged": frozenset(),
    "refinement": frozenset({StageGroup.LINK_REFINEMENT}),
    "fast": frozenset(StageGroup),
}
MAX_ROUNDS = 64


class RefinementDidNotEndError(RuntimeError):
    """The queue was still not empty after MAX_ROUNDS rounds (a backend bug)."""


@dataclass
class LinkCreation:
    """Backend-native outputs of link creation, plus the counts (host ints)."""

    scene: Any
    links: Any
    tree: Any
    recoded: Any
    counts: LinkCounts


def select_fused(backend: Backend, mode: Mode, group: StageGroup) -> Callable[..., Any] | None:
    """The fused path that replaces ``group`` in ``mode``: the backend's ``fused(group)`` where
    ``mode`` allows the group (``FUSED_IN_MODE``) and the backend's capabilities (read from the
    instance) declare it, else None (the stages run one by one)."""
    if group not in FUSED_IN_MODE[mode] or group not in backend.capabilities.fused:
        return None
    return backend.fused(group)


def untimed(backend: Backend) -> StageTimer:
    """A timer that marks nothing (no synchronisation added), for flows run outside a
    measurement: a fast path's discovery run, an export, a test."""
    return StageTimer(backend.clock(), enabled=False)


def chunked_roots(backend: Backend) -> bool:
    """Whether ``backend`` makes the root links a chunk at a time (``Backend.root_links``);
    else its root round is one chunk of ``initial_links``."""
    return type(backend).root_links is not Backend.root_links


def root_queues(backend: Backend, scene: Any) -> Iterator[tuple[int, Any]]:
    """The root round's queues, one per chunk of ``roots.root_chunks`` (the uploaded
    ``scene.geometry`` gives F), or the one queue of ``initial_links``: (root pairs the chunk
    covers, its queue of root links: the pairs the root oracle does not cull)."""
    if not chunked_roots(backend):
        yield num_root_pairs(scene.geometry.faces.count), backend.initial_links(scene)
        return
    for start, count in root_chunks(scene.geometry.faces.count):
        yield count, backend.root_links(scene, start, count)


def refine_links(backend: Backend, scene: Any, timer: StageTimer,
                 queue_lengths: list[int] | None = None,
                 chunk_lengths: list[list[int]] | None = None,
                 root_lengths: list[int] | None = None) -> tuple[Any, int]:
    """Breadth-first refinement: for each chunk of root links (``root_queues``), oracle ->
    scan -> refine until its queue is empty, the FINAL links of every chunk appended to one
    list. Only a chunk's links are queued at a time.

    Args:
        queue_lengths: if given, receives the number of links queued in each round, summed
            over the chunks (the first: the root pairs, every pair the root round decides,
            culled at the face level or not; the others from the scans' totals).
        chunk_lengths: if given, receives each chunk's queue lengths, one list per chunk (its
            root pairs first).
        root_lengths: if given, receives each chunk's root links: the pairs it materialised,
            those the root oracle does not cull (what round 0's queue holds).
    Returns:
        (final links, number of rounds: the most any chunk took).
    """
    links, most = None, 0
    lengths = queue_lengths if queue_lengths is not None else []
    for pairs, queue in root_queues(backend, scene):
        seen = [pairs]
        if root_lengths is not None:
            root_lengths.append(backend.num_links(queue))
        links, rounds = _refine_chunk(backend, scene, timer, queue, links, seen)
        most = max(most, rounds)
        lengths[:] = [a + b for a, b in itertools.zip_longest(lengths, seen, fillvalue=0)]
        if chunk_lengths is not None:
            chunk_lengths.append(seen)
    return links, most


def _refine_chunk(backend: Backend, scene: Any, timer: StageTimer, queue: Any, links: Any,
                  lengths: list[int]) -> tuple[Any, int]:
    for rounds in range(1, MAX_ROUNDS + 1):
        with timer.measure(Stage.ORACLE):
            decisions = backend.oracle(scene, queue)
        with timer.measure(Stage.SCAN):
            scan = backend.scan(decisions)
        with timer.measure(Stage.REFINE):
            queue, links = backend.refine(scene, queue, decisions, scan, links)
        if scan.num_children == 0:
            return links, rounds
        lengths.append(scan.num_children)
    raise RefinementDidNotEndError(f"{backend.name}: queue not empty after {MAX_ROUNDS} rounds")


def reduce_links(backend: Backend, scene: Any, tree: Any, recoded: Any, timer: StageTimer) -> Any:
    """Implicit Visibility: keep one link per receiver bin (write minimum, mark, compact)."""
    with timer.measure(Stage.WRITE_MINIMUM):
        minimum = backend.write_minimum(scene, tree, recoded)
    with timer.measure(Stage.MARK_LONGER):
        keep = backend.mark_longer_links(recoded, minimum)
    with timer.measure(Stage.COMPACT):
        return backend.compact_links(recoded, keep)


def _staged_link_creation(backend: Backend, scene: Any, config: LinkConfig, timer: StageTimer,
                          mode: Mode, queue_lengths: list[int], link_lengths: list[int] | None,
                          chunk_lengths: list[list[int]] | None = None,
                          root_lengths: list[int] | None = None
                          ) -> tuple[Any, Any, Any, int, int]:
    fused_refinement = select_fused(backend, mode, StageGroup.LINK_REFINEMENT)
    if fused_refinement is not None:
        with timer.measure(StageGroup.LINK_REFINEMENT):
            links, rounds = fused_refinement(scene)
        rounds = at_least_one_round(rounds)
    else:
        links, rounds = refine_links(backend, scene, timer, queue_lengths, chunk_lengths,
                                     root_lengths)
    if link_lengths is not None:
        link_lengths.append(backend.num_links(links))
    links, tree, recoded, before = finish_link_creation(backend, scene, config, links, timer,
                                                        link_lengths)
    return links, tree, recoded, rounds, before


def finish_link_creation(backend: Backend, scene: Any, config: LinkConfig, links: Any,
                         timer: StageTimer, link_lengths: list[int] | None = None
                         ) -> tuple[Any, Any, Any, int]:
    """Link creation after refinement, on the refinement's final ``links``: mark -> topology,
    ``config.push_down`` push-down rounds, bin search -> recode, and for IV the reduction.

    Args:
        link_lengths: if given, receives the number of final links after each push-down round.
    Returns:
        (final links after push-down, compact tree, recoded links, IV's recoded links before
        the reduction or -1 for AR).
    """
    with timer.measure(Stage.MARK):
        marks = backend.mark_used_patches(scene, links)
    with timer.measure(Stage.TOPOLOGY):
        tree = backend.compute_topology(scene, marks)
    for _ in range(config.push_down):
        with timer.measure(Stage.PUSH_DOWN):
            links = backend.push_down(scene, tree, links)
        if link_lengths is not None:
            link_lengths.append(backend.num_links(links))
    with timer.measure(Stage.BIN_SEARCH):
        bins = backend.bin_search(scene, links)
    with timer.measure(Stage.RECODE):
        recoded = backend.recode_links(scene, tree, links, bins)
    before = -1
    if config.method == "iv":
        before = backend.num_links(recoded)
        recoded = reduce_links(backend, scene, tree, recoded, timer)
    return links, tree, recoded, before


def create_links(backend: Backend, geometry: SceneGeometry, timer: StageTimer, mode: Mode = "staged",
                 scene: Any = None, link_lengths: list[int] | None = None,
                 chunk_lengths: list[list[int]] | None = None,
                 root_lengths: list[int] | None = None) -> LinkCreation:
    """Runs link creation for ``geometry`` (a SceneGeometry) on ``backend``.

    Args:
        scene: an already uploaded scene (from ``backend.upload(geometry)``), to leave the upload
            out of the timed work; uploaded (and timed as ``upload``) when None.
        link_lengths: if given (staged flow only), receives the number of final links after
            refinement and after each push-down round (host reads; for capacity planning).
        chunk_lengths: if given (staged flow only), receives each root chunk's queue lengths
            (``refine_links``).
        root_lengths: if given (staged flow only), receives each root chunk's root links
            (``refine_links``).
    """
    if scene is None:
        with timer.measure(Stage.UPLOAD):
            scene = backend.upload(geometry)
    fused = select_fused(backend, mode, StageGroup.LINK_CREATION)
    queue_lengths: list[int] = []
    if fused is not None:
        with timer.measure(StageGroup.LINK_CREATION):
            return fused_creation(backend, geometry, scene, fused(scene))
    links, tree, recoded, rounds, before = _staged_link_creation(
        backend, scene, geometry.config, timer, mode, queue_lengths, link_lengths, chunk_lengths,
        root_lengths)
    return _creation(backend, geometry, scene, links, tree, recoded, rounds, before,
                     tuple(queue_lengths))


def fused_creation(backend: Backend, geometry: SceneGeometry, scene: Any,
                   result: tuple) -> LinkCreation:
    """The LinkCreation of a fused link creation's ``(links, tree, recoded, rounds)``."""
    links, tree, recoded, rounds = result
    # The final links (pushed down) are recoded one to one: IV's count before reduction.
    before = backend.num_links(links) if geometry.config.method == "iv" else -1
    return _creation(backend, geometry, scene, links, tree, recoded, at_least_one_round(rounds),
                     before, ())


def at_least_one_round(rounds: int) -> int:
    """A fused path's round count as the staged flow counts it: every chunk runs round 0, even
    where the root oracle culled each of its pairs before they were queued (a fused path whose
    round 0 had no root link counts none)."""
    return max(int(rounds), 1)


def _creation(backend: Backend, geometry: SceneGeometry, scene: Any, links: Any, tree: Any,
              recoded: Any, rounds: int, before: int,
              queue_lengths: tuple[int, ...]) -> LinkCreation:
    num_patches = backend.num_patches(tree)
    num_links = backend.num_links(recoded)
    counts = LinkCounts(num_patches=num_patches, num_links=num_links,
                        megabytes=bins_megabytes(num_patches, geometry.config.bins), rounds=rounds,
                        num_links_before_reduction=before if before >= 0 else num_links,
                        queue_lengths=queue_lengths)
    return LinkCreation(scene=scene, links=links, tree=tree, recoded=recoded, counts=counts)
