"""The oracle as one Triton kernel: ``backends.torch.refine.oracle`` per queued link, the
decision code and the child count, from the same scene tables and in the same float32
operations (no contraction, IEEE division and square root), so the decisions are the eager
ones bit for bit."""

from __future__ import annotations

from backends.torch.kernels import triton

if triton is not None:
    import triton.language as tl

    @triton.jit
    def _load3(table, row, live):
        """(x, y, z) of row ``row`` of a (rows, 3) float32 table."""
        return (tl.load(table + row * 3, mask=live, other=0.0),
                tl.load(table + row * 3 + 1, mask=live, other=0.0),
                tl.load(table + row * 3 + 2, mask=live, other=0.0))

    @triton.jit
    def _solid_angle(area, nx, ny, nz, hx, hy, hz, dist2):
        """``A |n . d^| / |d|^2``, +inf where the centres coincide (``refine._solid_angle``)."""
        w = area * tl.abs(nx * hx + ny * hy + nz * hz) / dist2
        return tl.where(dist2 > 0.0, w, float("inf"))


def oracle_kernel(sender_ptr, receiver_ptr, count_ptr, n, node_face, centre, half, split_area,
                  normal, plane, extent, eps, omega_ptr, num_faces, decision_ptr, children_ptr,
                  packed_ptr, IV: tl.constexpr, HAS_COUNT: tl.constexpr,
                  PACKED: tl.constexpr, BLOCK: tl.constexpr):
    """Decision (int64 code of ``refine``) and child count (int64) of queued link i < n; with
    PACKED also ``children << 32 | (decision == FINAL)`` (int64, what the planned refinement
    scans). With HAS_COUNT, links at or past ``count_ptr[0]`` (a planned launch's padding,
    whose slots may hold anything) are CULL and not read."""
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
    csx, csy, csz = _load3(centre, s, live)
    crx, cry, crz = _load3(centre, r, live)
    nsx, nsy, nsz = _load3(normal, fs, live)
    nrx, nry, nrz = _load3(normal, fr, live)
    pair = fs * num_faces + fr
    pair_t = fr * num_faces + fs
    tolerance = tl.load(eps + pair, mask=live, other=0.0)
    spread_s = tl.load(half + s, mask=live, other=0.0) * tl.load(extent + pair, mask=live,
                                                                 other=0.0)
    h_s_max = ((nrx * csx + nry * csy + nrz * csz)
               - tl.load(plane + fr, mask=live, other=0.0) + spread_s)
    h_r_mid = (nsx * crx + nsy * cry + nsz * crz) - tl.load(plane + fs, mask=live, other=0.0)
    h_r_spread = tl.load(half + r, mask=live, other=0.0) * tl.load(extent + pair_t, mask=live,
                                                                   other=0.0)
    if IV:
        cull = (h_s_max <= tolerance) | (h_r_mid + h_r_spread <= tolerance)
    else:
        cull = (h_s_max <= tolerance) | (tl.abs(h_r_mid) + h_r_spread <= tolerance)
    dx, dy, dz = csx - crx, csy - cry, csz - crz
    dist2 = dx * dx + dy * dy + dz * dz
    length = tl.sqrt_rn(dist2)
    hx, hy, hz = dx / length, dy / length, dz / length
    omega = tl.load(omega_ptr)
    area_s = tl.load(split_area + s, mask=live, other=0.0)
    area_r = tl.load(split_area + r, mask=live, other=0.0)
    split_s = (_solid_angle(area_s, nsx, nsy, nsz, hx, hy, hz, dist2) > omega) & (area_s > 0.0)
    split_r = (_solid_angle(area_r, nrx, nry, nrz, hx, hy, hz, dist2) > omega) & (area_r > 0.0)
    decision = 1 + split_s.to(tl.int64) + 2 * split_r.to(tl.int64)
    decision = tl.where(cull | (live == 0), 0, decision)
    children = tl.where(decision == 4, 16, tl.where(decision >= 2, 4, 0)).to(tl.int64)
    tl.store(decision_ptr + i, decision, mask=store)
    tl.store(children_ptr + i, children, mask=store)
    if PACKED:
        tl.store(packed_ptr + i, (children << 32) | (decision == 1).to(tl.int64), mask=store)
