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
    of its 4 children's (``light.pull_mean``), in ``values`` and, with PAIR, in ``second``
    (AR's Lin beside Lout)."""
    i, entry, element, live = _entries(parents_ptr, m, row, BLOCK)
    parent = tl.load(parents_ptr + entry, mask=live, other=0)
    tl.store(values_ptr + parent * row + element,
             _mean_of_children(values_ptr, children_ptr, entry, element, row, live), mask=live)
    if PAIR:
        tl.store(second_ptr + parent * row + element,
                 _mean_of_children(second_ptr, children_ptr, entry, element, row, live),
                 mask=live)


def gather_ar_kernel(src_ptr, dst_ptr, kind_ptr, weight_ptr, count_ptr, n, exitant_ptr,
                     previous_ptr, incident_ptr, HAS_COUNT: tl.constexpr, BLOCK: tl.constexpr):
    """AR gather of link slot i < n (and below ``count_ptr[0]`` with HAS_COUNT): Lin[dst] +=
    w Lout[src] for a RADIANCE link, -w Lin_prev[src] for an ANTIRADIANCE one, by atomic adds
    of each of the 3 channels (``light.gather_into``); bins are flat (patch * nb + bin)."""
    i = tl.program_id(0) * BLOCK + tl.arange(0, BLOCK)
    live = i < n
    if HAS_COUNT:
        live = live & (i < tl.load(count_ptr))
    src = tl.load(src_ptr + i, mask=live, other=0)
    dst = tl.load(dst_ptr + i, mask=live, other=0)
    radiance = tl.load(kind_ptr + i, mask=live, other=0) == 0
    weight = tl.load(weight_ptr + i, mask=live, other=0.0)
    for c in tl.static_range(3):
        out = tl.load(exitant_ptr + src * 3 + c, mask=live & radiance, other=0.0)
        back = tl.load(previous_ptr + src * 3 + c, mask=live & ~radiance, other=0.0)
        tl.atomic_add(incident_ptr + dst * 3 + c, weight * tl.where(radiance, out, -back),
                      mask=live)


def local_kernel(leaves_ptr, count, face_ptr, incident_ptr, direct_ptr, cosine_ptr,
                 emission_ptr, albedo_ptr, exitant_ptr, nb, BLOCK: tl.constexpr):
    """Local step at leaf slot j < count (``light.local``): E = sum_b C_b Lin[leaf, b] (bins
    in order), Lout = Le + rho (E + E_direct) / pi written to every bin of the leaf."""
    j = tl.program_id(0) * BLOCK + tl.arange(0, BLOCK)
    live = j < count
    leaf = tl.load(leaves_ptr + j, mask=live, other=0)
    face = tl.load(face_ptr + leaf, mask=live, other=0)
    for c in tl.static_range(3):
        irradiance = tl.zeros((BLOCK,), dtype=tl.float32)
        for b in range(nb):
            irradiance += tl.load(cosine_ptr + b) * tl.load(
                incident_ptr + (leaf * nb + b) * 3 + c, mask=live, other=0.0)
        total = irradiance + tl.load(direct_ptr + leaf * 3 + c, mask=live, other=0.0)
        value = (tl.load(emission_ptr + face * 3 + c, mask=live, other=0.0)
                 + tl.load(albedo_ptr + face * 3 + c, mask=live, other=0.0) * total
                 / 3.141592653589793)
        for b in range(nb):
            tl.store(exitant_ptr + (leaf * nb + b) * 3 + c, value, mask=live)
