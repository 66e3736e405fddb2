"""One planned refinement round of ``fast_plan.TorchLowering``, the counts kept on the device:
in tensor ops (``eager_round``) or in Triton kernels where ``kernels.enabled``
(``kernel_round``; the same final links and counts). A round's state is one (4,) int64 tensor,
``RoundState``'s words: the queue's count, the final links so far, the rounds that had links and
the overflow flag, so that a round reads no host value and a CUDA graph can hold it.
"""

from __future__ import annotations

import torch

from backends.torch import kernels, refine
from backends.torch.kernels.refine import advance_kernel, refine_kernel
from backends.torch.scene import INDEX, Links, TorchScene, gather

#: The words of a round's state tensor, in order.
COUNT, FINALS, ROUNDS, OVERFLOW = range(4)


def expand(counts: torch.Tensor, ends: torch.Tensor,
           capacity: int) -> tuple[torch.Tensor, torch.Tensor]:
    """For ``capacity`` output slots of a list where item i fills ``counts[i]`` slots up to
    ``ends[i]`` (its inclusive scan; (N,) int64 each, N >= 1): the item of each slot and the
    slot's rank within it, (capacity,) int64 each. A binary search of each slot in ``ends``
    finds its item (``repeat_interleave`` without a host size; a running maximum, cummax,
    took 0.66 ms a round on an H100 against tens of microseconds); slots past the total
    belong to the last item with slots."""
    starts = ends - counts
    slots = torch.arange(capacity, device=counts.device)
    last = torch.clamp(ends[-1] - 1, min=-1)  # the last filled slot (-1: none, item 0)
    item = torch.searchsorted(ends, torch.minimum(slots, last), right=True)
    return item, slots - gather(starts, item)


def root_pair(scene: TorchScene) -> torch.Tensor:
    """(2,) int64: the first root link's sender and receiver, the roots of faces 0 and 1 (a
    scene file has 2 faces at least); node 0 twice for a scene built with one face, which has
    no link to place."""
    if scene.num_faces < 2:
        return torch.zeros(2, dtype=INDEX, device=scene.device)
    return scene.tree_offset[:2].clone()


def root_state(state: torch.Tensor, kept: torch.Tensor, slots: int) -> torch.Tensor:
    """The (4,) int64 state before round 0 of a root chunk of ``kept`` root links (0-dim
    int64 on the device) in ``slots`` queue slots, after the chunks of ``state``: their final
    links kept, no round run yet; more links than slots: count 0 and the overflow flag."""
    over = kept > slots
    state = state.clone()
    state[COUNT] = torch.where(over, torch.zeros_like(kept), kept)
    state[OVERFLOW] = state[OVERFLOW] | over.to(INDEX)
    state[ROUNDS].zero_()
    return state


def placeholder(links: Links, valid: torch.Tensor) -> Links:
    """``links`` with the slots past ``valid`` replaced by slot 0 (a real link when any)."""
    s, r = links.sender, links.receiver
    return Links.of(torch.where(valid, s, s[:1]), torch.where(valid, r, r[:1]))


def start_state(queue: Links) -> torch.Tensor:
    """The (4,) int64 state before round 0 of the root links ``queue``."""
    state = torch.zeros(4, dtype=INDEX, device=queue.sender.device)
    state[COUNT].fill_(queue.sender.shape[0])   # a fill, not a host copy (graph capture)
    return state


def eager_round(scene: TorchScene, queue: Links, state: torch.Tensor, final: torch.Tensor,
                following: int) -> tuple[Links, torch.Tensor]:
    """One planned round in tensor ops: oracle of the first ``state[COUNT]`` queued links,
    FINAL links into ``final`` ((2, capacity + 1) int64, the last slot a spare) after the
    ``state[FINALS]`` there, children into a queue of ``following`` slots (none where
    ``following`` is 0: any child then raises the overflow flag).

    Returns:
        (next queue, next state); the queue is ``queue`` itself where ``following`` is 0.
    """
    capacity = final.shape[1] - 1
    count, num_final = state[COUNT], state[FINALS]
    decision = refine.oracle(scene, queue, count).decision
    is_final = decision == refine.FINAL
    final_end = num_final + torch.cumsum(is_final, 0)
    slot = torch.where(is_final & (final_end <= capacity), final_end - 1, capacity)
    final[0].index_copy_(0, slot, queue.sender)
    final[1].index_copy_(0, slot, queue.receiver)
    counts = refine.child_counts(decision)
    ends = torch.cumsum(counts, 0)
    if following:
        parent, rank = expand(counts, ends, following)
        queue = refine.children_at(scene, queue, decision, parent, rank)
    children = ends[-1]
    limit = torch.full_like(children, following)
    overflow = state[OVERFLOW] | (children > limit).to(INDEX)
    rounds = state[ROUNDS] + (count > 0).to(INDEX)
    return queue, torch.stack([torch.minimum(children, limit), final_end[-1], rounds, overflow])


def kernel_round(scene: TorchScene, queue: Links, state: torch.Tensor, final: torch.Tensor,
                 following: int) -> Links:
    """``eager_round`` in Triton kernels (CUDA), three launches and a scan: the oracle writes
    the packed counts ``children << 32 | final``, ``torch.cumsum`` scans them,
    ``refine_kernel`` writes finals into ``final`` and children at their offsets, and
    ``advance_kernel`` updates ``state`` in place. Slots of the next queue past its count are
    left as they are (the next oracle does not read them). Returns the next queue (no slots
    where ``following`` is 0)."""
    device, dim = scene.device, queue.sender.shape[0]
    count, num_final = state[COUNT:COUNT + 1], state[FINALS:FINALS + 1]
    packed = torch.empty(dim, dtype=INDEX, device=device)
    decision = refine._oracle_kernel(scene, queue, count, packed).decision
    ends = torch.cumsum(packed, 0)
    nxt = Links.of(torch.empty(following, dtype=INDEX, device=device),
                   torch.empty(following, dtype=INDEX, device=device))
    kernels.launch(refine_kernel, dim, queue.sender, queue.receiver, decision, ends, count, dim,
                   num_final, final.shape[1] - 1, scene.nodes.child0, final[0], final[1],
                   nxt.sender, nxt.receiver, following)
    kernels.launch(advance_kernel, 1, ends, dim - 1, state, following)
    return nxt
