"""Triton kernels of ``backends.torch.refine`` and of a planned refinement round.

``oracle_kernel`` is ``refine.oracle`` per queued link: the decision code and the child count,
from the same scene tables and in the same float32 operations (no contraction, IEEE division
and square root), so the decisions are the eager ones bit for bit. ``refine_kernel`` is one
planned round's writes: each queued link writes itself to the final list if FINAL and its 4 or
16 children to the next queue if split (s-children major, as ``refine.children_at``), at the
offsets of the scan of the oracle's packed counts (``children << 32 | final``). It replaces the
eager round's slot expansion (a binary search of every child slot), the children's gathers and
the final list's scatter.
"""

from __future__ import annotations

from backends.torch.kernels import triton
from framework.toolkit import EPS_RELATIVE_TO_DIAGONAL

if triton is not None:
    import triton.language as tl

    _INF: tl.constexpr = tl.constexpr(float("inf"))
    _EPS_RELATIVE: tl.constexpr = tl.constexpr(EPS_RELATIVE_TO_DIAGONAL)

    @triton.jit
    def load3(table, row, live):
        """(x, y, z) of row ``row`` of a (rows, 3) table (float32 or float64), 0 where not
        ``live``."""
        return (tl.load(table + row * 3, mask=live, other=0.0),
                tl.load(table + row * 3 + 1, mask=live, other=0.0),
                tl.load(table + row * 3 + 2, mask=live, other=0.0))

    @triton.jit
    def row3(table, row):
        """(x, y, z) of row ``row`` (one scalar, in range) of a (rows, 3) table."""
        return tl.load(table + row * 3), tl.load(table + row * 3 + 1), tl.load(table + row * 3 + 2)

    @triton.jit
    def dot3(ax, ay, az, bx, by, bz):
        """``patch.dot``'s order: the three products, then (x + y) + z."""
        return ax * bx + ay * by + az * bz

    @triton.jit
    def cross3(ax, ay, az, bx, by, bz):
        """``a x b`` in ``np.cross``' order: a1 b2 - a2 b1, a2 b0 - a0 b2, a0 b1 - a1 b0."""
        return ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx

    @triton.jit
    def pair_eps(box_min, box_max, fs, fr, live):
        """The plane tolerance of a link between faces fs and fr (float32): EPS_RELATIVE times
        the diagonal ``sqrt((x^2 + y^2) + z^2)`` of the bounding box of both faces, from the
        (F, 3) float32 boxes. Its eager twin is ``patch_faces.pair_eps``, the same operations."""
        lsx, lsy, lsz = load3(box_min, fs, live)
        lrx, lry, lrz = load3(box_min, fr, live)
        hsx, hsy, hsz = load3(box_max, fs, live)
        hrx, hry, hrz = load3(box_max, fr, live)
        dx = tl.maximum(hsx, hrx) - tl.minimum(lsx, lrx)
        dy = tl.maximum(hsy, hry) - tl.minimum(lsy, lry)
        dz = tl.maximum(hsz, hrz) - tl.minimum(lsz, lrz)
        return _EPS_RELATIVE * tl.sqrt_rn(dot3(dx, dy, dz, dx, dy, dz))

    @triton.jit
    def corner_spread(nx, ny, nz, u, v, face, live):
        """``|n . u| + |n . v|`` (float32) of the sides u, v of ``face`` (rows of the (F, 3)
        float32 tables) and the normal n. Its eager twin is ``patch_faces.corner_spread``."""
        ux, uy, uz = load3(u, face, live)
        vx, vy, vz = load3(v, face, live)
        return tl.abs(dot3(nx, ny, nz, ux, uy, uz)) + tl.abs(dot3(nx, ny, nz, vx, vy, vz))

    @triton.jit
    def _solid_angle(area, nx, ny, nz, hx, hy, hz, dist2):
        """``A |n . d^| / |d|^2``, +inf where the centres coincide (``refine._solid_angle``)."""
        w = tl.div_rn(area * tl.abs(nx * hx + ny * hy + nz * hz), dist2)
        return tl.where(dist2 > 0.0, w, _INF)


def oracle_kernel(sender_ptr, receiver_ptr, count_ptr, n, node_face, centre, half, split_area,
                  normal, plane, u, v, box_min, box_max, omega_ptr, decision_ptr, children_ptr,
                  packed_ptr, IV: tl.constexpr, HAS_COUNT: tl.constexpr,
                  PACKED: tl.constexpr, BLOCK: tl.constexpr):
    """Decision (int64 code of ``refine``) and child count (int64) of queued link i < n; with
    PACKED also ``children << 32 | (decision == FINAL)`` (int64, what the planned refinement
    scans). With HAS_COUNT, links at or past ``count_ptr[0]`` (a planned launch's padding,
    whose slots may hold anything) are CULL and not read. Face tables: ``normal``, ``u``,
    ``v``, ``box_min``, ``box_max`` (F, 3) and ``plane`` (F,), float32; the tolerance and the
    corner spreads are made per link from them (``pair_eps``, ``corner_spread``)."""
    i = tl.program_id(0) * BLOCK + tl.arange(0, BLOCK)
    store = i < n
    if HAS_COUNT:
        live = store & (i < tl.load(count_ptr))
    else:
        live = store
    s = tl.load(sender_ptr + i, mask=live, other=0)
    r = tl.load(receiver_ptr + i, mask=live, other=0)
    fs = tl.load(node_face + s, mask=live, other=0)
    fr = tl.load(node_face + r, mask=live, other=0)
    csx, csy, csz = load3(centre, s, live)
    crx, cry, crz = load3(centre, r, live)
    nsx, nsy, nsz = load3(normal, fs, live)
    nrx, nry, nrz = load3(normal, fr, live)
    tolerance = pair_eps(box_min, box_max, fs, fr, live)
    spread_s = tl.load(half + s, mask=live, other=0.0) * corner_spread(nrx, nry, nrz, u, v, fs,
                                                                       live)
    h_s_max = ((nrx * csx + nry * csy + nrz * csz)
               - tl.load(plane + fr, mask=live, other=0.0) + spread_s)
    h_r_mid = (nsx * crx + nsy * cry + nsz * crz) - tl.load(plane + fs, mask=live, other=0.0)
    h_r_spread = tl.load(half + r, mask=live, other=0.0) * corner_spread(nsx, nsy, nsz, u, v,
                                                                         fr, live)
    if IV:
        cull = (h_s_max <= tolerance) | (h_r_mid + h_r_spread <= tolerance)
    else:
        cull = (h_s_max <= tolerance) | (tl.abs(h_r_mid) + h_r_spread <= tolerance)
    dx, dy, dz = csx - crx, csy - cry, csz - crz
    dist2 = dx * dx + dy * dy + dz * dz
    length = tl.sqrt_rn(dist2)
    hx, hy, hz = tl.div_rn(dx, length), tl.div_rn(dy, length), tl.div_rn(dz, length)
    omega = tl.load(omega_ptr)
    area_s = tl.load(split_area + s, mask=live, other=0.0)
    area_r = tl.load(split_area + r, mask=live, other=0.0)
    split_s = (_solid_angle(area_s, nsx, nsy, nsz, hx, hy, hz, dist2) > omega) & (area_s > 0.0)
    split_r = (_solid_angle(area_r, nrx, nry, nrz, hx, hy, hz, dist2) > omega) & (area_r > 0.0)
    decision = 1 + split_s.to(tl.int64) + 2 * split_r.to(tl.int64)
    decision = tl.where(cull | ~live, 0, decision)
    children = tl.where(decision == 4, 16, tl.where(decision >= 2, 4, 0)).to(tl.int64)
    tl.store(decision_ptr + i, decision, mask=store)
    tl.store(children_ptr + i, children, mask=store)
    if PACKED:
        tl.store(packed_ptr + i, (children << 32) | (decision == 1).to(tl.int64), mask=store)


def refine_kernel(sender_ptr, receiver_ptr, decision_ptr, ends_ptr, count_ptr, n,
                  num_final_ptr, capacity, child0_ptr, final_s_ptr, final_r_ptr, next_s_ptr,
                  next_r_ptr, following, BLOCK: tl.constexpr):
    """Queued link i < ``count_ptr[0]`` (of a launch of n): ``ends`` is the inclusive scan of
    the packed counts (int64); finals go to slot ``num_final_ptr[0]`` + their offset when below
    ``capacity``, children to their offset when below ``following`` (more raise the plan's
    overflow flag, which the caller takes from the scan's total)."""
    i = tl.program_id(0) * BLOCK + tl.arange(0, BLOCK)
    valid = (i < n) & (i < tl.load(count_ptr))
    s = tl.load(sender_ptr + i, mask=valid, other=0)
    r = tl.load(receiver_ptr + i, mask=valid, other=0)
    decision = tl.load(decision_ptr + i, mask=valid, other=0)
    children = tl.where(decision == 4, 16, tl.where(decision >= 2, 4, 0)).to(tl.int64)
    is_final = decision == 1
    start = tl.load(ends_ptr + i, mask=valid, other=0) - ((children << 32)
                                                         | is_final.to(tl.int64))
    final_slot = tl.load(num_final_ptr) + (start & 0xFFFFFFFF)
    keep = valid & is_final & (final_slot < capacity)
    tl.store(final_s_ptr + final_slot, s, mask=keep)
    tl.store(final_r_ptr + final_slot, r, mask=keep)
    split_s = (decision == 2) | (decision == 4)
    split_r = (decision == 3) | (decision == 4)
    s_base = tl.where(split_s, tl.load(child0_ptr + s, mask=valid & split_s, other=0), s)
    r_base = tl.where(split_r, tl.load(child0_ptr + r, mask=valid & split_r, other=0), r)
    first = start >> 32
    for rank in tl.static_range(16):
        slot = first + rank
        write = valid & (rank < children) & (slot < following)
        q_s = tl.where(decision == 4, rank >> 2, tl.where(decision == 2, rank, 0))
        q_r = tl.where(decision == 4, rank & 3, tl.where(decision == 3, rank, 0))
        tl.store(next_s_ptr + slot, s_base + q_s, mask=write)
        tl.store(next_r_ptr + slot, r_base + q_r, mask=write)


def advance_kernel(ends_ptr, last, state_ptr, following, BLOCK: tl.constexpr):
    """A planned round's bookkeeping in one program: from the scan's total ``ends[last]``
    (``children << 32 | finals``) and the round's ``state`` (int64 count, final links, rounds,
    overflow), the next state: rounds + 1 where the round had links, finals added, overflow
    where the children pass ``following``, the count the children clamped to ``following``."""
    total = tl.load(ends_ptr + last)
    count = tl.load(state_ptr)
    children = total >> 32
    tl.store(state_ptr + 1, tl.load(state_ptr + 1) + (total & 0xFFFFFFFF))
    tl.store(state_ptr + 2, tl.load(state_ptr + 2) + (count > 0).to(tl.int64))
    tl.store(state_ptr + 3, tl.load(state_ptr + 3) | (children > following).to(tl.int64))
    tl.store(state_ptr, tl.minimum(children, following))
