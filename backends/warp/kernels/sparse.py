"""Kernels of the sparse light storage (docs/spec-choices.md, "Sparse light storage"), one
thread per link, received bin, relay triple or patch. Lout and the irradiance are one vec3 a
patch; AR's G and Lin_prev one vec3 a received or sender bin. Slots and indices are int32;
``LOSER`` marks an IV link that never carries light (``framework.flow.sparse_layout``).
"""

from __future__ import annotations

import warp as wp

wp.set_module_options({"enable_backward": False})

from backends.warp.patch import RADIANCE

LOSER = wp.constant(-2)


@wp.kernel
def gather_ar_sparse_kernel(src: wp.array(dtype=wp.int32), kind: wp.array(dtype=wp.int32),
                            weight: wp.array(dtype=wp.float32),
                            link_received: wp.array(dtype=wp.int32),
                            link_sender: wp.array(dtype=wp.int32), half: wp.int32,
                            exitant: wp.array(dtype=wp.vec3),
                            antiradiance: wp.array(dtype=wp.vec3),
                            gathered: wp.array(dtype=wp.vec3)):
    """Per link: ``G[slot] += w Lout[src patch]`` (RADIANCE) or ``-= w Lin_prev[sender slot]``."""
    tid = wp.tid()
    value = wp.vec3()
    if kind[tid] == RADIANCE:
        value = exitant[src[tid] / half]
    else:
        value = -antiradiance[link_sender[tid]]
    wp.atomic_add(gathered, link_received[tid], weight[tid] * value)


@wp.kernel
def received_irradiance_kernel(received: wp.array(dtype=wp.int32),
                               gathered: wp.array(dtype=wp.vec3),
                               cosine_weight: wp.array(dtype=wp.float32), half: wp.int32,
                               irradiance: wp.array(dtype=wp.vec3)):
    """Per received bin: ``e[patch] += C_b G[slot]``."""
    tid = wp.tid()
    key = received[tid]
    wp.atomic_add(irradiance, key / half, cosine_weight[key % half] * gathered[tid])


@wp.kernel
def gather_iv_sparse_kernel(src: wp.array(dtype=wp.int32), dst: wp.array(dtype=wp.int32),
                            weight: wp.array(dtype=wp.float32),
                            replaced: wp.array(dtype=wp.int32),
                            cosine_weight: wp.array(dtype=wp.float32), half: wp.int32,
                            exitant: wp.array(dtype=wp.vec3),
                            irradiance: wp.array(dtype=wp.vec3)):
    """Per winning link k: ``d[receiver patch] += C_b (w_k Lout[src_k] - w_r Lout[src_r])``,
    r the link it replaces (none: 0)."""
    tid = wp.tid()
    before = replaced[tid]
    if before == LOSER:
        return
    value = weight[tid] * exitant[src[tid] / half]
    if before >= 0:
        value = value - weight[before] * exitant[src[before] / half]
    wp.atomic_add(irradiance, dst[tid] / half, cosine_weight[dst[tid] % half] * value)


@wp.kernel
def push_sparse_kernel(parents: wp.array(dtype=wp.int32), first_child: wp.array(dtype=wp.int32),
                       irradiance: wp.array(dtype=wp.vec3)):
    """Per inner patch of one level: its irradiance added to its 4 children's."""
    p = parents[wp.tid()]
    for q in range(4):
        irradiance[first_child[p] + q] = irradiance[first_child[p] + q] + irradiance[p]


@wp.kernel
def pull_sparse_kernel(parents: wp.array(dtype=wp.int32), first_child: wp.array(dtype=wp.int32),
                       exitant: wp.array(dtype=wp.vec3)):
    """Per inner patch of one level: Lout = the mean of its 4 children's."""
    p = parents[wp.tid()]
    c = first_child[p]
    exitant[p] = 0.25 * (exitant[c] + exitant[c + 1] + exitant[c + 2] + exitant[c + 3])


@wp.kernel
def relay_kernel(relay_received: wp.array(dtype=wp.int32),
                 relay_sender: wp.array(dtype=wp.int32), relay_factor: wp.array(dtype=wp.float32),
                 gathered: wp.array(dtype=wp.vec3), antiradiance: wp.array(dtype=wp.vec3)):
    """Per relay triple: ``Lin_prev[sender slot] += factor G[received slot]``."""
    tid = wp.tid()
    value = relay_factor[tid] * gathered[relay_received[tid]]
    wp.atomic_add(antiradiance, relay_sender[tid], value)


@wp.kernel
def leaf_sparse_kernel(face: wp.array(dtype=wp.int32), first_child: wp.array(dtype=wp.int32),
                       albedo: wp.array(dtype=wp.vec3), emission: wp.array(dtype=wp.vec3),
                       direct: wp.array(dtype=wp.vec3), irradiance: wp.array(dtype=wp.vec3),
                       exitant: wp.array(dtype=wp.vec3)):
    """Per compact leaf: ``Lout = Le + rho (E_direct + E) / pi``."""
    p = wp.tid()
    if first_child[p] >= 0:
        return
    f = face[p]
    exitant[p] = emission[f] + wp.cw_mul(albedo[f], direct[p] + irradiance[p]) / 3.14159265358979


# ----- IV's layout on the device: the link each link replaces in its bin ----------------------
@wp.func
def find_key(keys: wp.array(dtype=wp.int32), count: wp.int32, key: wp.int32) -> wp.int32:
    """Slot of ``key`` in the sorted ``keys[:count]``, -1 where absent (binary search)."""
    lo = int(0)
    hi = count
    while lo < hi:
        mid = (lo + hi) / 2
        if keys[mid] < key:
            lo = mid + 1
        else:
            hi = mid
    if lo < count and keys[lo] == key:
        return lo
    return -1


@wp.kernel
def iota_kernel(values: wp.array(dtype=wp.int32)):
    """``values[i] = i``."""
    values[wp.tid()] = wp.tid()


@wp.kernel
def nearest_above_kernel(dst: wp.array(dtype=wp.int32), parent: wp.array(dtype=wp.int32),
                         keys: wp.array(dtype=wp.int32), order: wp.array(dtype=wp.int32),
                         count: wp.int32, half: wp.int32, above: wp.array(dtype=wp.int32)):
    """Per link: the link received in its bin at the nearest strict ancestor of its receiver
    (``keys``: the links' ``dst`` sorted, ``order``: their link indices), -1 where none."""
    i = wp.tid()
    b = dst[i] % half
    p = parent[dst[i] / half]
    found = int(-1)
    while p >= 0 and found < 0:
        slot = find_key(keys, count, p * half + b)
        if slot >= 0:
            found = order[slot]
        p = parent[p]
    above[i] = found


@wp.kernel
def replaced_kernel(dst: wp.array(dtype=wp.int32), dist: wp.array(dtype=wp.float32),
                    level: wp.array(dtype=wp.int32), above: wp.array(dtype=wp.int32),
                    at_level: wp.int32, half: wp.int32, holder: wp.array(dtype=wp.int32),
                    replaced: wp.array(dtype=wp.int32)):
    """Per link received at level ``at_level`` (launched level by level, roots first): it wins
    its bin where no link above holds it or its distance is at most the holder's; ``holder``
    is the link holding the bin at its receiver, ``replaced`` the one it replaces or LOSER."""
    i = wp.tid()
    if level[dst[i] / half] != at_level:
        return
    before = int(-1)
    if above[i] >= 0:
        before = holder[above[i]]
    if before < 0 or dist[i] <= dist[before]:
        holder[i] = i
        replaced[i] = before
    else:
        holder[i] = before
        replaced[i] = LOSER


# ----- AR's layout on the device: the distinct bins, the links' slots, the pull's relay -------
SENTINEL = wp.constant(2147483647)  # sorts after every bin key: a link that reads no bin


@wp.kernel
def sender_keys_kernel(src: wp.array(dtype=wp.int32), kind: wp.array(dtype=wp.int32),
                       keys: wp.array(dtype=wp.int32)):
    """Per link: its sender bin where it reads Lin_prev (ANTIRADIANCE), else SENTINEL."""
    i = wp.tid()
    keys[i] = SENTINEL
    if kind[i] != RADIANCE:
        keys[i] = src[i]


@wp.kernel
def heads_kernel(keys: wp.array(dtype=wp.int32), flags: wp.array(dtype=wp.int32)):
    """Per position of the sorted ``keys``: 1 where a distinct bin key starts, else 0."""
    i = wp.tid()
    flags[i] = 0
    if keys[i] != SENTINEL and (i == 0 or keys[i] != keys[i - 1]):
        flags[i] = 1


@wp.kernel
def slots_kernel(keys: wp.array(dtype=wp.int32), order: wp.array(dtype=wp.int32),
                 flags: wp.array(dtype=wp.int32), starts: wp.array(dtype=wp.int32),
                 bins: wp.array(dtype=wp.int32), link_slot: wp.array(dtype=wp.int32)):
    """Per sorted position (``starts``: the exclusive scan of ``flags``): the distinct bins in
    order, and each link's slot among them (-1 for SENTINEL)."""
    i = wp.tid()
    slot = starts[i] + flags[i] - 1
    if flags[i] == 1:
        bins[slot] = keys[i]
    if keys[i] == SENTINEL:
        slot = -1
    link_slot[order[i]] = slot


@wp.kernel
def relay_kernel_pass(walk: wp.array(dtype=wp.int32), into: wp.array(dtype=wp.int32),
                      count: wp.int32, parent: wp.array(dtype=wp.int32), half: wp.int32,
                      up: wp.int32, offsets: wp.array(dtype=wp.int32), base: wp.int32,
                      write: wp.int32, counts: wp.array(dtype=wp.int32),
                      relay_received: wp.array(dtype=wp.int32),
                      relay_sender: wp.array(dtype=wp.int32),
                      relay_factor: wp.array(dtype=wp.float32)):
    """Per bin slot i of ``walk``: its patch's ancestors (``up``: received bins, from the patch
    itself, factor 4^-k; else sender bins, from the parent, factor 1) whose same bin is in
    ``into``. Counts them into ``counts`` or (``write``) writes the triples from
    ``base + offsets[i]``."""
    i = wp.tid()
    b = walk[i] % half
    p = walk[i] / half
    factor = float(1.0)
    if up == 0:
        p = parent[p]
    found = int(0)
    while p >= 0:
        slot = find_key(into, count, p * half + b)
        if slot >= 0:
            if write != 0:
                at = base + offsets[i] + found
                relay_factor[at] = factor
                if up != 0:
                    relay_received[at] = i
                    relay_sender[at] = slot
                else:
                    relay_received[at] = slot
                    relay_sender[at] = i
            found += 1
        if up != 0:
            factor = factor * 0.25
        p = parent[p]
    if write == 0:
        counts[i] = found
