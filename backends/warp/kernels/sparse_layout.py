"""Kernels of the sparse light storage's layout on the device (``framework.flow.sparse_layout``),
resolved once per link set through a table over the bins (``patch x n/2 + bin``, int32, the
tree's C x n/2 bins): a bin is found by its key in one read, where a search of the links'
sorted keys took a binary search per ancestor.

IV: ``link_at[key]`` the link received in the bin (one a bin: the reduced links), -1 where none;
each link then walks its receiver's ancestors once (``resolve_iv_kernel``). AR: ``received`` and
``sender`` the inclusive scans of the bins' marks (a bin's slot is its scan value - 1, and it is
in the set where the scan steps), one count pass of the relay per bin, its scan, and one write
pass. Threads past a list's device length (``count[0]``) return.
"""

from __future__ import annotations

import warp as wp

wp.set_module_options({"enable_backward": False})

from backends.warp.patch import RADIANCE

NONE = wp.constant(-1)
LOSER = wp.constant(-2)


@wp.kernel
def link_at_kernel(dst: wp.array(dtype=wp.int32), count: wp.array(dtype=wp.int32),
                   link_at: wp.array(dtype=wp.int32)):
    """Per link i < count[0]: ``link_at[dst[i]] = i`` (``link_at`` filled with -1 before)."""
    i = wp.tid()
    if i < count[0]:
        link_at[dst[i]] = i


@wp.kernel
def resolve_iv_kernel(dst: wp.array(dtype=wp.int32), dist: wp.array(dtype=wp.float32),
                      count: wp.array(dtype=wp.int32), parent: wp.array(dtype=wp.int32),
                      link_at: wp.array(dtype=wp.int32), half: wp.int32,
                      replaced: wp.array(dtype=wp.int32)):
    """Per link i < count[0]: the link holding its bin just above its receiver is the shortest
    link of that bin on the receiver's strict ancestors, ties to the deepest (the push's rule
    applied from the roots down); i replaces it where its distance is at most that link's
    (NONE where no link is above), else it is a LOSER."""
    i = wp.tid()
    if i >= count[0]:
        return
    b = dst[i] % half
    p = parent[dst[i] / half]
    holder = int(NONE)
    while p >= 0:
        j = link_at[p * half + b]
        if j >= 0:
            if holder < 0 or dist[j] < dist[holder]:
                holder = j
        p = parent[p]
    if holder < 0 or dist[i] <= dist[holder]:
        replaced[i] = holder
    else:
        replaced[i] = LOSER


@wp.kernel
def mark_bins_kernel(src: wp.array(dtype=wp.int32), dst: wp.array(dtype=wp.int32),
                     kind: wp.array(dtype=wp.int32), count: wp.array(dtype=wp.int32),
                     received: wp.array(dtype=wp.int32), sender: wp.array(dtype=wp.int32)):
    """Per link i < count[0]: marks its receiver bin, and its sender bin where it reads
    Lin_prev (ANTIRADIANCE); both tables zeroed before (every writer writes 1)."""
    i = wp.tid()
    if i >= count[0]:
        return
    received[dst[i]] = 1
    if kind[i] != RADIANCE:
        sender[src[i]] = 1


@wp.func
def slot_in(scan: wp.array(dtype=wp.int32), key: wp.int32) -> wp.int32:
    """The slot of bin ``key`` in a set given by the inclusive scan of its marks, -1 where the
    bin is not in it."""
    before = int(0)
    if key > 0:
        before = scan[key - 1]
    if scan[key] == before:
        return -1
    return before


@wp.func
def relay_walk(into: wp.array(dtype=wp.int32), parent: wp.array(dtype=wp.int32),
               start: wp.int32, b: wp.int32, half: wp.int32, slot: wp.int32, up: wp.int32,
               write: wp.int32, at: wp.int32, relay_received: wp.array(dtype=wp.int32),
               relay_sender: wp.array(dtype=wp.int32),
               relay_factor: wp.array(dtype=wp.float32)) -> wp.int32:
    """From patch ``start`` up to its root, the patches whose bin b is in the set ``into``
    (its inclusive scan): each a triple of ``slot`` (a received slot where ``up``, its factor
    4^-levels up, else a sender slot, factor 1), written from ``at`` where ``write``; returns
    how many."""
    found = int(0)
    factor = float(1.0)
    p = int(start)
    while p >= 0:
        other = slot_in(into, p * half + b)
        if other >= 0:
            if write != 0:
                relay_factor[at + found] = factor
                if up != 0:
                    relay_received[at + found] = slot
                    relay_sender[at + found] = other
                else:
                    relay_received[at + found] = other
                    relay_sender[at + found] = slot
            found += 1
        if up != 0:
            factor = factor * 0.25
        p = parent[p]
    return found


@wp.kernel
def relay_bins_kernel(received: wp.array(dtype=wp.int32), sender: wp.array(dtype=wp.int32),
                      parent: wp.array(dtype=wp.int32), half: wp.int32, write: wp.int32,
                      offsets: wp.array(dtype=wp.int32), counts: wp.array(dtype=wp.int32),
                      relay_received: wp.array(dtype=wp.int32),
                      relay_sender: wp.array(dtype=wp.int32),
                      relay_factor: wp.array(dtype=wp.float32),
                      received_keys: wp.array(dtype=wp.int32),
                      sender_keys: wp.array(dtype=wp.int32)):
    """Per bin key k (``received``, ``sender``: the sets' inclusive scans): the relay triples
    of k, a sender bin's received bins at its patch's strict ancestors (factor 1) and a
    received bin's sender bins at its patch and above (factor 4^-levels up). Counts them into
    ``counts[k]``, or (``write``) writes them from ``offsets[k]`` and k at its slot of each
    set it is in (the sets' sorted keys)."""
    k = wp.tid()
    b = k % half
    at = int(0)
    if write != 0:
        at = offsets[k]
    found = int(0)
    s = slot_in(sender, k)
    if s >= 0:
        if write != 0:
            sender_keys[s] = k
        found += relay_walk(received, parent, parent[k / half], b, half, s, 0, write, at,
                            relay_received, relay_sender, relay_factor)
    r = slot_in(received, k)
    if r >= 0:
        if write != 0:
            received_keys[r] = k
        found += relay_walk(sender, parent, k / half, b, half, r, 1, write, at + found,
                            relay_received, relay_sender, relay_factor)
    if write == 0:
        counts[k] = found


@wp.kernel
def totals_kernel(received: wp.array(dtype=wp.int32), sender: wp.array(dtype=wp.int32),
                  counts: wp.array(dtype=wp.int32), offsets: wp.array(dtype=wp.int32),
                  totals: wp.array(dtype=wp.int32)):
    """One thread: (3,) the received bins, the sender bins and the relay's triples (the last
    entries of the scans over the table's bins)."""
    last = received.shape[0] - 1
    totals[0] = received[last]
    totals[1] = sender[last]
    totals[2] = offsets[last] + counts[last]


@wp.kernel
def link_slots_kernel(src: wp.array(dtype=wp.int32), dst: wp.array(dtype=wp.int32),
                      kind: wp.array(dtype=wp.int32), count: wp.array(dtype=wp.int32),
                      received: wp.array(dtype=wp.int32), sender: wp.array(dtype=wp.int32),
                      link_received: wp.array(dtype=wp.int32),
                      link_sender: wp.array(dtype=wp.int32)):
    """Per link i < count[0]: its receiver bin's slot, and its sender bin's (-1 for RADIANCE)."""
    i = wp.tid()
    if i >= count[0]:
        return
    link_received[i] = slot_in(received, dst[i])
    link_sender[i] = -1
    if kind[i] != RADIANCE:
        link_sender[i] = slot_in(sender, src[i])


@wp.kernel
def patch_received_kernel(received: wp.array(dtype=wp.int32), half: wp.int32,
                          patch_received: wp.array(dtype=wp.int32)):
    """Per patch slot p of C + 1: the slot of its first received bin (``received``: the set's
    inclusive scan over the C x n/2 bins; p = C: the set's length)."""
    p = wp.tid()
    patch_received[p] = 0
    if p > 0:
        patch_received[p] = received[p * half - 1]
