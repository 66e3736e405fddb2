"""Triton kernel of ``backends.torch.light_direct``'s direct light on CUDA, where every segment is
tested against every face: one launch for E_direct at every leaf, where the eager code takes
about 70 kernels (its (leaves, samples, faces) temporaries in blocks, and the matrix products of
the projections and of the sum over the samples).

Per leaf the kernel takes ``light_direct._irradiance``'s float32 light geometry (IEEE square
root and divisions) and its float64 shadow test (``segments_blocked``: each end projected on
every face's rows n, A, B, the crossing's t, a and b) sample by sample, and sums the samples in
their order. The eager code's projections and sum are matrix products, whose order of
summation is the library's: the kernel's sums may differ from them in the last bits.
"""

from __future__ import annotations

from backends.torch.kernels import triton

if triton is not None:
    import triton.language as tl

    from backends.torch.kernels.refine import dot3, load3, row3

    @triton.jit
    def _project(x, y, z, planes_ptr, row):
        """x, y, z (float64) on row ``row`` of the (3F, 3) float64 plane rows."""
        px, py, pz = row3(planes_ptr, row)
        return dot3(x, y, z, px, py, pz)

    @triton.jit
    def _blocked(sx, sy, sz, ex, ey, ez, planes_ptr, offsets_ptr, f):
        """Whether the float64 segment from (sx, sy, sz) to (ex, ey, ez) crosses a face (closed
        parallelogram) within its open interior t in (0, 1), from either side."""
        blocked = sx != sx   # all False, of the segment's shape
        for g in range(f):
            start_n = _project(sx, sy, sz, planes_ptr, g)
            start_a = _project(sx, sy, sz, planes_ptr, f + g)
            start_b = _project(sx, sy, sz, planes_ptr, 2 * f + g)
            denom = _project(ex, ey, ez, planes_ptr, g) - start_n
            t = -(start_n - tl.load(offsets_ptr + g)) / denom   # float64: IEEE
            a = (start_a - tl.load(offsets_ptr + f + g)) + t * (
                _project(ex, ey, ez, planes_ptr, f + g) - start_a)
            b = (start_b - tl.load(offsets_ptr + 2 * f + g)) + t * (
                _project(ex, ey, ez, planes_ptr, 2 * f + g) - start_b)
            crossing = (denom != 0.0) & (t > 0.0) & (t < 1.0) & (a >= 0.0) & (a <= 1.0)
            blocked = blocked | (crossing & (b >= 0.0) & (b <= 1.0))
        return blocked


def direct_kernel(leaves_ptr, count, key_ptr, node_face_ptr, centre_ptr, centre64_ptr,
                  normal_ptr, normal64_ptr, point_ptr, light_normal_ptr, radiance_ptr, area_ptr,
                  point64_ptr, s, planes_ptr, offsets_ptr, f, direct_ptr, SHADOW: tl.constexpr,
                  BLOCK: tl.constexpr):
    """E_direct (float32, 3 channels) of leaf slot j < count into row ``leaves[j]`` of
    ``direct``, from the s light samples (float32 centre, normal, radiance, dA; float64
    centre), each blocked or not by the f faces (``light_direct.plane_arrays``' (3F, 3) rows and
    (3F,) offsets, float64); the segment starts SHADOW m along the float64 normal (a constant, so
    that it enters the float64 sums unrounded)."""
    j = tl.program_id(0) * BLOCK + tl.arange(0, BLOCK)
    live = j < count
    leaf = tl.load(leaves_ptr + j, mask=live, other=0)
    key = tl.load(key_ptr + leaf, mask=live, other=0)
    face = tl.load(node_face_ptr + key, mask=live, other=0)
    cx, cy, cz = load3(centre_ptr, key, live)
    nx, ny, nz = load3(normal_ptr, face, live)
    mx, my, mz = load3(normal64_ptr, face, live)
    sx, sy, sz = load3(centre64_ptr, key, live)
    sx, sy, sz = sx + SHADOW * mx, sy + SHADOW * my, sz + SHADOW * mz
    red = tl.zeros((BLOCK,), dtype=tl.float32)
    green = tl.zeros((BLOCK,), dtype=tl.float32)
    blue = tl.zeros((BLOCK,), dtype=tl.float32)
    for k in range(s):
        px, py, pz = row3(point_ptr, k)
        ox, oy, oz = px - cx, py - cy, pz - cz
        dist2 = dot3(ox, oy, oz, ox, oy, oz)
        length = tl.sqrt_rn(dist2)
        wx, wy, wz = tl.div_rn(ox, length), tl.div_rn(oy, length), tl.div_rn(oz, length)
        cos_r = tl.maximum(dot3(wx, wy, wz, nx, ny, nz), 0.0)
        lx, ly, lz = row3(light_normal_ptr, k)
        cos_l = tl.maximum(-dot3(wx, wy, wz, lx, ly, lz), 0.0)
        geometric = tl.div_rn(cos_r * cos_l, dist2) * tl.load(area_ptr + k)
        ex, ey, ez = row3(point64_ptr, k)
        seen = ~_blocked(sx, sy, sz, ex, ey, ez, planes_ptr, offsets_ptr, f)
        weight = tl.where(seen & live, geometric, 0.0)
        rx, ry, rz = row3(radiance_ptr, k)
        red += weight * rx
        green += weight * ry
        blue += weight * rz
    tl.store(direct_ptr + leaf * 3, red, mask=live)
    tl.store(direct_ptr + leaf * 3 + 1, green, mask=live)
    tl.store(direct_ptr + leaf * 3 + 2, blue, mask=live)
