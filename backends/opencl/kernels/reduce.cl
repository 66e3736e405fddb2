/* The Implicit Visibility reduction (ALGORITHM.md section 4): write minimum, mark longer
 * links, compact. One work-item per link: recoded links (the staged stages), or final links
 * keyed by link_keys (the fused path, which then lists the kept ones: keep_one_pass or
 * compact_kept). Requires common.cl and recode.cl. */

#ifdef HAVE_INT64_ATOMICS
#pragma OPENCL EXTENSION cl_khr_int64_base_atomics : enable
#pragma OPENCL EXTENSION cl_khr_int64_extended_atomics : enable

/* The key ordered by (dist, sender): the bits of a non-negative float order as the float. */
inline ulong nearest_key(float d, int s) { return ((ulong)as_uint(d) << 32) | (uint)s; }

/* Write minimum, one pass: atom_min of (dist bits, sender) per receiver bin.
 * alpha: ulong (NP * n/2), filled with ULONG_MAX first. */
__kernel void write_minimum_key(__global const int *dst, __global const float *dist,
                                __global const int *sender, COUNT_ARGS,
                                __global ulong *alpha)
{
    const int count = COUNT_OF();
    int gid = get_global_id(0);
    if (gid >= count)
        return;
    atom_min(alpha + dst[gid], nearest_key(dist[gid], sender[gid]));
}

/* Mark longer links, one-pass form: keep the link whose key is its bin's minimum.
 * keep: char (count). */
__kernel void mark_longer_key(__global const int *dst, __global const float *dist,
                              __global const int *sender, COUNT_ARGS,
                              __global const ulong *alpha, __global char *keep)
{
    const int count = COUNT_OF();
    int gid = get_global_id(0);
    if (gid >= count)
        return;
    keep[gid] = alpha[dst[gid]] == nearest_key(dist[gid], sender[gid]);
}
#endif

/* Write minimum, two passes, pass 1: atomic_min of the dist bits per receiver bin.
 * alpha_dist: uint (NP * n/2), filled with UINT_MAX first. */
__kernel void write_minimum_dist(__global const int *dst, __global const float *dist,
                                 COUNT_ARGS, __global uint *alpha_dist)
{
    const int count = COUNT_OF();
    int gid = get_global_id(0);
    if (gid >= count)
        return;
    atomic_min(alpha_dist + dst[gid], as_uint(dist[gid]));
}

/* Write minimum, pass 2: the smallest sender among the links at the bin's minimum dist.
 * alpha_sender: int (NP * n/2), filled with INT_MAX first. */
__kernel void write_minimum_sender(__global const int *dst, __global const float *dist,
                                   __global const int *sender, COUNT_ARGS,
                                   __global const uint *alpha_dist, __global int *alpha_sender)
{
    const int count = COUNT_OF();
    int gid = get_global_id(0);
    if (gid >= count)
        return;
    int bin = dst[gid];
    if (as_uint(dist[gid]) == alpha_dist[bin])
        atomic_min(alpha_sender + bin, sender[gid]);
}

/* Mark longer links, two-pass form. keep: char (count). */
__kernel void mark_longer_pair(__global const int *dst, __global const float *dist,
                               __global const int *sender, COUNT_ARGS,
                               __global const uint *alpha_dist,
                               __global const int *alpha_sender, __global char *keep)
{
    const int count = COUNT_OF();
    int gid = get_global_id(0);
    if (gid >= count)
        return;
    int bin = dst[gid];
    keep[gid] = as_uint(dist[gid]) == alpha_dist[bin] && sender[gid] == alpha_sender[bin];
}

/* Compact links: copies the kept recoded links to their offsets (exclusive scan of keep,
 * int (count + 1)); every array is (count) in and (kept) out. */
__kernel void compact_links(__global const char *keep, __global const int *offsets,
                            COUNT_ARGS,
                            __global const int *src, __global const int *dst,
                            __global const char *kind, __global const int *sender,
                            __global const float *weight, __global const float *dist,
                            __global int *src_out, __global int *dst_out,
                            __global char *kind_out, __global int *sender_out,
                            __global float *weight_out, __global float *dist_out)
{
    const int count = COUNT_OF();
    int gid = get_global_id(0);
    if (gid >= count || !keep[gid])
        return;
    int at = offsets[gid];
    src_out[at] = src[gid];
    dst_out[at] = dst[gid];
    kind_out[at] = kind[gid];
    sender_out[at] = sender[gid];
    weight_out[at] = weight[gid];
    dist_out[at] = dist[gid];
}

/* Compact kept: the index of every kept link at its offset (exclusive scan of keep, int
 * (count + 1)), the list that recode_kept recodes. kept: int (kept links). */
__kernel void compact_kept(__global const char *keep, __global const int *offsets,
                           COUNT_ARGS, __global int *kept)
{
    const int count = COUNT_OF();
    int gid = get_global_id(0);
    if (gid >= count || !keep[gid])
        return;
    kept[offsets[gid]] = gid;
}


/* IV's fused path before the reduction, one work-item per final link: its bins (search_bins:
 * fb_s, fb_r, kind), what the minimum per receiver bin orders it by without its form factor
 * (dst = compact receiver * n/2 + fb_r, the sender's compact index, link_distance: the values
 * recode_links computes for them, bit for bit) and, where alpha is not NULL (64-bit atomics;
 * filled with ULONG_MAX first), write_minimum_key's atom_min of its key. Without alpha the two
 * passes of 32-bit atomics follow (write_minimum_dist, write_minimum_sender).
 * compact: int (T); fb_s, fb_r, dst, sender: int (count); kind: char (count); dist: float
 * (count); alpha: ulong (NP * n/2) or NULL. */
__kernel void link_keys(__global const int2 *links, COUNT_ARGS, SCENE_ARGS, FACES64_ARG,
                        const int k, __global const int *compact, const int front_bins,
                        __global int *fb_s, __global int *fb_r, __global char *kind,
                        __global int *dst, __global int *sender, __global float *dist,
                        __global ulong *alpha)
{
    const int count = COUNT_OF();
    int gid = get_global_id(0);
    if (gid >= count)
        return;
    int2 link = links[gid];
    Patch s = patch_at(SCENE, link.x);
    Patch r = patch_at(SCENE, link.y);
    int bin_r = store_bins(faces, faces64, node_ids, link, &s, &r, k, 1, gid, fb_s, fb_r, kind);
    int key_dst = compact[link.y] * front_bins + bin_r, key_sender = compact[link.x];
    float key_dist = link_distance(faces64, node_ids, link, &s, &r);
    dst[gid] = key_dst;
    sender[gid] = key_sender;
    dist[gid] = key_dist;
#ifdef HAVE_INT64_ATOMICS
    if (alpha)
        atom_min(alpha + key_dst, nearest_key(key_dist, key_sender));
#endif
}
