"""Triton kernels of ``backends.torch.light``'s walk over the compact tree on CUDA: one launch
per level for push (AR) and for pull, where the eager code takes 4 (push) and 3 per pulled
array (pull) per level, so that a bounce is about 25 launches instead of about 80.

Light is (C, nb, 3) float32, a row of ``row`` = 3 nb values per compact patch. A level's
``parents`` (M,) and ``children`` (M, 4) int64 may be padded to their room by repeating their
first entry (``light.Hierarchy``): pull writes the same value for a repeated entry, and push,
which adds in place, skips an entry that repeats the first.
"""

from __future__ import annotations

from backends.torch.kernels import triton

if triton is not None:
    import triton.language as tl

    @triton.jit
    def _entries(parents_ptr, m, row, BLOCK: tl.constexpr):
        """(item, entry, element, live) of this program's items of a level's m * row."""
        i = tl.program_id(0) * BLOCK + tl.arange(0, BLOCK)
        live = i < m * row
        return i, i // row, i % row, live

    @triton.jit
    def _mean_of_children(values_ptr, children_ptr, entry, element, row, live):
        """The mean of the 4 children's values, summed in child order."""
        total = tl.load(values_ptr + tl.load(children_ptr + entry * 4, mask=live, other=0)
                        * row + element, mask=live, other=0.0)
        for k in tl.static_range(1, 4):
            child = tl.load(children_ptr + entry * 4 + k, mask=live, other=0)
            total += tl.load(values_ptr + child * row + element, mask=live, other=0.0)
        return total / 4.0


def push_ar_kernel(incident_ptr, parents_ptr, children_ptr, m, row, BLOCK: tl.constexpr):
    """AR push of one level: item (entry, element) < m * row adds the parent's Lin to each of
    its 4 children's (``light.push``); an entry past 0 whose parent is the first entry's is
    padding and adds nothing."""
    i, entry, element, live = _entries(parents_ptr, m, row, BLOCK)
    parent = tl.load(parents_ptr + entry, mask=live, other=0)
    live = live & ((entry == 0) | (parent != tl.load(parents_ptr)))
    value = tl.load(incident_ptr + parent * row + element, mask=live, other=0.0)
    for k in tl.static_range(4):
        child = tl.load(children_ptr + entry * 4 + k, mask=live, other=0)
        at = incident_ptr + child * row + element
        tl.store(at, tl.load(at, mask=live, other=0.0) + value, mask=live)


def pull_kernel(values_ptr, second_ptr, parents_ptr, children_ptr, m, row,
                PAIR: tl.constexpr, BLOCK: tl.constexpr):
    """Pull of one level: item (entry, element) < m * row sets the parent's value to the mean
    of its 4 children's (``light._pull_mean``), in ``values`` and, with PAIR, in ``second``
    (AR's Lin beside Lout)."""
    i, entry, element, live = _entries(parents_ptr, m, row, BLOCK)
    parent = tl.load(parents_ptr + entry, mask=live, other=0)
    tl.store(values_ptr + parent * row + element,
             _mean_of_children(values_ptr, children_ptr, entry, element, row, live), mask=live)
    if PAIR:
        tl.store(second_ptr + parent * row + element,
                 _mean_of_children(second_ptr, children_ptr, entry, element, row, live),
                 mask=live)
