"""Bin search and recode as one Triton kernel: ``backends.torch.recode.bin_search`` and
``recode_links`` per final link, without the front bins going through memory between them.

The same operations as the eager code. Bin search: ``d = c_s - c_r``, ``|d|^2`` and the kind
``n_s . d`` in float64 from the float64 centres, ``w^ = d / |d|`` rounded once to float32, the
front bins in float32 (``patch.front_bin``: products and sums in its order, IEEE division).
Its angle ``atan2(y, x)`` is taken in float64 and rounded once to float32, the correctly
rounded float32 value but for one in about 2^29 (torch's own float32 atan2 is within an ulp
or two of it; at the box's exact diagonals and axes all of them agree).

The form factor (``patch.form_factor`` with recode's half sides, ``patch_faces.half_sides``),
unrolled over the 4 corners: corners, heights and cuts in float32, the clipped polygon's
vertices widened once to float64, Lambert's edge terms and their sum in float64, the result
rounded to float32. The angle of an edge term is ``atan2(|a x b|, a . b)``. Both angles use
Cephes' arctangent (range reduction and a rational function, about one float64 rounding),
since Triton's interpreter has no libdevice.
"""

from __future__ import annotations

import math

from backends.torch.kernels import triton
from framework.toolkit import ANTIRADIANCE, RADIANCE

if triton is not None:
    import triton.language as tl

    from backends.torch.kernels.refine import load3

    _RADIANCE: tl.constexpr = tl.constexpr(RADIANCE)
    _ANTIRADIANCE: tl.constexpr = tl.constexpr(ANTIRADIANCE)
    _PI: tl.constexpr = tl.constexpr(math.pi)
    _HALF_PI: tl.constexpr = tl.constexpr(math.pi / 2)
    _QUARTER_PI: tl.constexpr = tl.constexpr(math.pi / 4)
    _INF: tl.constexpr = tl.constexpr(float("inf"))
    _TAN_3PI_8: tl.constexpr = tl.constexpr(2.41421356237309504880)
    _MOREBITS: tl.constexpr = tl.constexpr(6.123233995736765886130e-17)
    _P0: tl.constexpr = tl.constexpr(-8.750608600031904122785e-1)
    _P1: tl.constexpr = tl.constexpr(-1.615753718733365076637e1)
    _P2: tl.constexpr = tl.constexpr(-7.500855792314704667340e1)
    _P3: tl.constexpr = tl.constexpr(-1.228866684490136173410e2)
    _P4: tl.constexpr = tl.constexpr(-6.485021904942025371773e1)
    _Q0: tl.constexpr = tl.constexpr(2.485846490142306297962e1)
    _Q1: tl.constexpr = tl.constexpr(1.650270098316988542046e2)
    _Q2: tl.constexpr = tl.constexpr(4.328810604912902668951e2)
    _Q3: tl.constexpr = tl.constexpr(4.853903996359136964868e2)
    _Q4: tl.constexpr = tl.constexpr(1.945506571482613964425e2)

    @triton.jit
    def _atan(x):
        """arctan of float64 x >= 0 (+inf gives pi/2), Cephes' ``atan``."""
        big = x > _TAN_3PI_8
        mid = (x > 0.66) & (x <= _TAN_3PI_8)
        r = tl.where(big, -1.0 / x, tl.where(mid, (x - 1.0) / (x + 1.0), x))
        # The constants join a float64 tensor before tl.where: a where of two Python floats
        # is float32 (pi/2 would enter as 1.5707963705, and exact axis directions would fall
        # into the sector below).
        zero = tl.zeros_like(x)
        base = tl.where(big, zero + _HALF_PI, tl.where(mid, zero + _QUARTER_PI, zero))
        z = r * r
        p = (((_P0 * z + _P1) * z + _P2) * z + _P3) * z + _P4
        q = ((((z + _Q0) * z + _Q1) * z + _Q2) * z + _Q3) * z + _Q4
        z = r * (z * p / q) + r
        z = z + tl.where(big, zero + _MOREBITS, tl.where(mid, zero + 0.5 * _MOREBITS, zero))
        return base + z

    @triton.jit
    def _atan2(y, x):
        """atan2 of float64 y and x in [-pi, pi], for arguments without -0 (``atan2(0, 0)``
        is 0, ``atan2(0, x < 0)`` is pi)."""
        ay, ax = tl.abs(y), tl.abs(x)
        ratio = tl.where(ax > 0.0, ay / tl.where(ax > 0.0, ax, 1.0),
                         tl.where(ay > 0.0, _INF, 0.0))
        angle = _atan(ratio)
        angle = tl.where(x < 0.0, _PI - angle, angle)
        return tl.where(y < 0.0, -angle, angle)

    @triton.jit
    def _edge_term(ax, ay, az, bx, by, bz):
        """Lambert's term ``gamma z . normalize(a x b)`` of the edge a -> b (float64), 0 for a
        degenerate edge (``patch.edge_term``)."""
        cx = ay * bz - az * by
        cy = az * bx - ax * bz
        cz = ax * by - ay * bx
        length = tl.sqrt(cx * cx + cy * cy + cz * cz)
        term = _atan2(length, ax * bx + ay * by + az * bz) * cz / length
        return tl.where(length > 0.0, term, 0.0)

    @triton.jit
    def _form_factor(dx, dy, dz, ux, uy, uz, vx, vy, vz):
        """F (float32) of the sender quad ``d + a u + b v`` (a, b in [-1, 1]) clipped to z >= 0,
        d, u, v float32 in the receiver's frame (``patch.form_factor``)."""
        total = tl.zeros_like(dx).to(tl.float64)
        zero = tl.zeros_like(dx)
        exit_x, exit_y, exit_z = zero, zero, zero
        entry_x, entry_y, entry_z = zero, zero, zero
        any_leaving = zero != zero   # all false
        for k in tl.static_range(4):
            # Corner k is cu u + cv v, the next corner nu u + nv v, the edge between them
            # eu u + ev v (``patch.CORNER_U`` .. ``EDGE_V``).
            if k == 0:
                cu, cv, nu, nv, eu, ev = -1.0, -1.0, 1.0, -1.0, 2.0, 0.0
            elif k == 1:
                cu, cv, nu, nv, eu, ev = 1.0, -1.0, 1.0, 1.0, 0.0, 2.0
            elif k == 2:
                cu, cv, nu, nv, eu, ev = 1.0, 1.0, -1.0, 1.0, -2.0, 0.0
            else:
                cu, cv, nu, nv, eu, ev = -1.0, 1.0, -1.0, -1.0, 0.0, -2.0
            cx, cy, cz = cu * ux + cv * vx, cu * uy + cv * vy, cu * uz + cv * vz
            nx, ny, nz = nu * ux + nv * vx, nu * uy + nv * vy, nu * uz + nv * vz
            ex, ey, ez = eu * ux + ev * vx, eu * uy + ev * vy, eu * uz + ev * vz
            h, h_next = dz + cz, dz + nz
            inside, inside_next = h >= 0.0, h_next >= 0.0
            t = tl.where(inside != inside_next, tl.div_rn(h, h - h_next), 0.0)
            cut_x, cut_y, cut_z = cx + t * ex, cy + t * ey, cz + t * ez
            leaving = inside & (h_next < 0.0)
            entering = (h < 0.0) & inside_next
            exit_x += tl.where(leaving, cut_x, 0.0)
            exit_y += tl.where(leaving, cut_y, 0.0)
            exit_z += tl.where(leaving, cut_z, 0.0)
            entry_x += tl.where(entering, cut_x, 0.0)
            entry_y += tl.where(entering, cut_y, 0.0)
            entry_z += tl.where(entering, cut_z, 0.0)
            any_leaving = any_leaving | leaving
            ax = dx.to(tl.float64) + tl.where(inside, cx, cut_x).to(tl.float64)
            ay = dy.to(tl.float64) + tl.where(inside, cy, cut_y).to(tl.float64)
            az = dz.to(tl.float64) + tl.where(inside, cz, cut_z).to(tl.float64)
            bx = dx.to(tl.float64) + tl.where(inside_next, nx, cut_x).to(tl.float64)
            by = dy.to(tl.float64) + tl.where(inside_next, ny, cut_y).to(tl.float64)
            bz = dz.to(tl.float64) + tl.where(inside_next, nz, cut_z).to(tl.float64)
            term = _edge_term(ax, ay, az, bx, by, bz)
            total += tl.where(inside | inside_next, term, 0.0)
        closing = _edge_term(dx.to(tl.float64) + exit_x.to(tl.float64),
                             dy.to(tl.float64) + exit_y.to(tl.float64),
                             dz.to(tl.float64) + exit_z.to(tl.float64),
                             dx.to(tl.float64) + entry_x.to(tl.float64),
                             dy.to(tl.float64) + entry_y.to(tl.float64),
                             dz.to(tl.float64) + entry_z.to(tl.float64))
        total += tl.where(any_leaving, closing, 0.0)
        return (tl.abs(total) / (2.0 * _PI)).to(tl.float32)

    @triton.jit
    def _frame(tangent, bitangent, normal, face, live):
        """The frame (t, b, n) of ``face``, 9 components of the (F, 3) tables' dtype."""
        tx, ty, tz = load3(tangent, face, live)
        bx, by, bz = load3(bitangent, face, live)
        nx, ny, nz = load3(normal, face, live)
        return tx, ty, tz, bx, by, bz, nx, ny, nz

    @triton.jit
    def _in_frame(x, y, z, tx, ty, tz, bx, by, bz, nx, ny, nz):
        """(x, y, z) in the frame (t, b, n): three dot products in ``patch.dot``'s order."""
        return (x * tx + y * ty + z * tz, x * bx + y * by + z * bz,
                x * nx + y * ny + z * nz)

    @triton.jit
    def _front_bin(x, y, z, sign, k):
        """Front bin fb (int64) of ``sign w`` (sign +1 or -1) for a float64 unit direction w
        of float64 frame components x, y, z; k bands of z per hemisphere (``patch.front_bin``
        in GEOMETRY, the reference's operations in its order)."""
        x, y, z = x * sign, y * sign, z * sign
        # + 0.0 turns an exact -0 into +0, as in the eager code.
        x, y, z = x + 0.0, y + 0.0, tl.maximum(z, 0.0)
        bands = k * 1.0
        top = 2.0 * bands - 1.0
        pi = tl.zeros_like(x) + _PI   # float64 pi, as the reference's np.pi
        angle = _atan2(y, x)
        iz = tl.minimum(tl.maximum(tl.floor((z + 1.0) * bands), 0.0), top)
        ip = tl.minimum(tl.maximum(tl.floor((angle + pi) * bands / pi), 0.0), top)
        return ((iz - bands) * (2.0 * bands) + ip).to(tl.int64)

    @triton.jit
    def _offset(centre64, s, r, live):
        """``d = c_s - c_r`` (float64 x3), ``|d|^2``, ``|d|`` (1 where not ``live``) and
        ``w^ = d / |d|`` (float64 x3), from the (T, 3) float64 centres."""
        csx, csy, csz = load3(centre64, s, live)
        crx, cry, crz = load3(centre64, r, live)
        dx, dy, dz = csx - crx, csy - cry, csz - crz
        dist2 = dx * dx + dy * dy + dz * dz
        length = tl.sqrt(tl.where(live, dist2, 1.0))
        return dx, dy, dz, dist2, length, dx / length, dy / length, dz / length

    @triton.jit
    def _radiance(normal64, fs, dx, dy, dz, live, IV: tl.constexpr):
        """Whether the link is RADIANCE: ``n_s . (-d) > 0`` in float64; IV: always."""
        if IV:
            return live | ~live
        nx, ny, nz = load3(normal64, fs, live)
        return nx * dx + ny * dy + nz * dz < 0.0

    @triton.jit
    def _sender_sides(u, v, fs, half, s, trx, try_, trz, brx, bry, brz, nrx, nry, nrz, live):
        """The sender's half sides ``h u_s``, ``h v_s`` in the receiver's frame (float32 x6),
        from the (F, 3) float32 sides ``u``, ``v`` of its face, the (T,) half sizes and the
        receiver's float32 frame: one dot product a component, times h. Its eager twin is
        ``patch_faces.half_sides``, the same operations."""
        h = tl.load(half + s, mask=live, other=0.0)
        usx, usy, usz = load3(u, fs, live)
        vsx, vsy, vsz = load3(v, fs, live)
        ux, uy, uz = _in_frame(usx, usy, usz, trx, try_, trz, brx, bry, brz, nrx, nry, nrz)
        vx, vy, vz = _in_frame(vsx, vsy, vsz, trx, try_, trz, brx, bry, brz, nrx, nry, nrz)
        return ux * h, uy * h, uz * h, vx * h, vy * h, vz * h


def bin_search_recode_kernel(sender_ptr, receiver_ptr, count_ptr, index_ptr, n, node_face,
                             centre64, half, compact, normal64, tangent64, bitangent64,
                             tangent, bitangent, normal, u, v, cosine_weight, k, front_bins,
                             src_ptr, dst_ptr, kind_ptr, weight_ptr, dist_ptr, dist2_ptr,
                             sender_index_ptr, IV: tl.constexpr, HAS_COUNT: tl.constexpr,
                             INDEXED: tl.constexpr, BLOCK: tl.constexpr):
    """Recoded link i < n, from its sender and receiver TREE nodes (int64): src, dst and the
    sender's compact index (int64), kind (int8), weight, dist and dist2 (float32), each (n,).

    Tables: node face (T,) int64, ``centre64`` (T, 3) float64, half size (T,) float32, the
    compact indices (T,) int64, the frame in float64 (``normal64``, ``tangent64``,
    ``bitangent64``: the bin search's, (F, 3) each) and in float32 (the form factor's), the
    faces' sides ``u``, ``v`` (F, 3) float32, the cosine weights (n/2,) float32; k bands, n/2
    ``front_bins``. With HAS_COUNT, links at or past ``count_ptr[0]`` (a planned launch's
    padding) are not read and get the record of no link: bins 0, weight 0, dist +inf. With
    INDEXED, record i is of link ``index_ptr[i]`` (int64) of the sender and receiver lists
    (IV's kept links, recoded after the reduction).
    """
    i = tl.program_id(0) * BLOCK + tl.arange(0, BLOCK)
    store = i < n
    if HAS_COUNT:
        live = store & (i < tl.load(count_ptr))
    else:
        live = store
    if INDEXED:
        link = tl.load(index_ptr + i, mask=live, other=0)
    else:
        link = i
    s = tl.load(sender_ptr + link, mask=live, other=0)
    r = tl.load(receiver_ptr + link, mask=live, other=0)
    fs = tl.load(node_face + s, mask=live, other=0)
    fr = tl.load(node_face + r, mask=live, other=0)
    dx, dy, dz, dist2, length, wx, wy, wz = _offset(centre64, s, r, live)
    radiance = _radiance(normal64, fs, dx, dy, dz, live, IV)
    tx, ty, tz, bx, by, bz, nx, ny, nz = _frame(tangent64, bitangent64, normal64, fr, live)
    x, y, z = _in_frame(wx, wy, wz, tx, ty, tz, bx, by, bz, nx, ny, nz)
    fb_r = _front_bin(x, y, z, 1.0, k)
    tx, ty, tz, bx, by, bz, nx, ny, nz = _frame(tangent64, bitangent64, normal64, fs, live)
    x, y, z = _in_frame(wx, wy, wz, tx, ty, tz, bx, by, bz, nx, ny, nz)
    fb_s = _front_bin(x, y, z, tl.where(radiance, -1.0, 1.0), k)   # -w^ or +w^
    trx, try_, trz, brx, bry, brz, nrx, nry, nrz = _frame(tangent, bitangent, normal, fr, live)
    lx, ly, lz = _in_frame(dx.to(tl.float32), dy.to(tl.float32), dz.to(tl.float32),
                           trx, try_, trz, brx, bry, brz, nrx, nry, nrz)
    ux, uy, uz, vx, vy, vz = _sender_sides(u, v, fs, half, s, trx, try_, trz, brx, bry, brz,
                                           nrx, nry, nrz, live)
    factor = _form_factor(lx, ly, lz, ux, uy, uz, vx, vy, vz)
    pi = tl.zeros_like(factor) + _PI   # pi rounded to float32, as torch takes math.pi
    weight = tl.div_rn(pi * factor, tl.load(cosine_weight + fb_r, mask=live, other=1.0))
    if IV:
        weight = tl.maximum(weight, 1.0)
    s_idx = tl.load(compact + s, mask=live, other=0)
    r_idx = tl.load(compact + r, mask=live, other=0)
    tl.store(src_ptr + i, tl.where(live, s_idx * front_bins + fb_s, 0), mask=store)
    tl.store(dst_ptr + i, tl.where(live, r_idx * front_bins + fb_r, 0), mask=store)
    tl.store(sender_index_ptr + i, s_idx, mask=store)
    kind = tl.where(radiance | ~live, _RADIANCE, _ANTIRADIANCE).to(tl.int8)
    tl.store(kind_ptr + i, kind, mask=store)
    tl.store(weight_ptr + i, tl.where(live, weight, 0.0), mask=store)
    tl.store(dist_ptr + i, tl.where(live, length.to(tl.float32), _INF), mask=store)
    tl.store(dist2_ptr + i, tl.where(live, dist2.to(tl.float32), _INF), mask=store)
