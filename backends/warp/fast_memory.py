"""Device memory a plan's arrays share where their lifetimes within a replay do not overlap.

A replay runs in phases: the refinement rounds (their queues and, in three-pass form, the
per-link decisions, counts and offsets), then everything after (the push-down scratch, the
bins' slots of a segmented recode, the IV minimum per bin with each link's bins and the kept
links' indices). No array of one phase is read in the other, and a replay's results (links,
tree, recoded links) live in arrays of their own, so the phases' arrays are views at the start
of one buffer of the larger phase's size. For IV at 256 bins, A_min 1/1024 the later phase is
the larger (about 42 MB, 28 MB of it the minimum per bin), and the queues (11 MB) lie under it.
"""

from __future__ import annotations

import warp as wp

#: Bytes between the starts of the views: the alignment of any dtype they hold.
ALIGN = 256
#: (name, elements, Warp dtype) of one array of a phase.
Part = tuple[str, int, object]


def _aligned(nbytes: int) -> int:
    return -(-nbytes // ALIGN) * ALIGN


class PhaseMemory:
    """One device buffer holding each phase's arrays from its start.

    Args:
        device: Warp device name.
        phases: per phase, its arrays (name, elements, dtype); names are unique.
    Attributes:
        arrays: name -> (elements,) array of its dtype, a view of the buffer (an empty array
            of its own where the part has no elements).
        nbytes: the buffer's bytes (the largest phase); ``unshared``: the phases' sum.
    """

    def __init__(self, device: str, phases: list[list[Part]]):
        placed, sizes = [], []
        for parts in phases:
            offset = 0
            for name, count, dtype in parts:
                placed.append((name, offset, count, dtype))
                offset += _aligned(count * wp.types.type_size_in_bytes(dtype))
            sizes.append(offset)
        self.nbytes, self.unshared = max(sizes, default=0), sum(sizes)
        self.buffer = wp.empty(max(self.nbytes, ALIGN), dtype=wp.uint8, device=device)
        self.arrays = {
            name: (wp.array(ptr=self.buffer.ptr + offset, dtype=dtype, shape=(count,),
                            device=device) if count else wp.empty(0, dtype=dtype, device=device))
            for name, offset, count, dtype in placed}
