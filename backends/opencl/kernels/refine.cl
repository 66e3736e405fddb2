/* Link refinement (ALGORITHM.md section 4): the oracle and the refine step, one work-item per
 * queued link. Links are int2 (sender, receiver) global TREE indices. Requires common.cl and
 * patch.cl. */

/* Solid angle A |n . d^| / |d|^2 of a patch seen along d^ at squared distance dist2. */
inline float solid_angle(float area, float3 normal, float3 d_hat, float dist2)
{
    return dist2 > 0.0f ? area * fabs(dot3(normal, d_hat)) / dist2 : INFINITY;
}

/* Max over the corners of the height n . (corner - origin) above a plane. */
inline float max_height(const Patch *p, float3 origin, float3 normal, int absolute)
{
    float h = -INFINITY;
    for (int c = 0; c < 4; ++c) {
        float hc = dot3(p->corner[c] - origin, normal);
        h = fmax(h, absolute ? fabs(hc) : hc);
    }
    return h;
}

/* Plane tolerance of a link between faces fs and fr: eps_relative times the diagonal of the
 * bounding box of the two faces. */
inline float pair_eps(__global const float4 *faces, int fs, int fr, float eps_relative)
{
    __global const float4 *a = faces + FACE_STRIDE * fs;
    __global const float4 *b = faces + FACE_STRIDE * fr;
    float3 low = fmin(a[FACE_BOX_MIN].xyz, b[FACE_BOX_MIN].xyz);
    float3 high = fmax(a[FACE_BOX_MAX].xyz, b[FACE_BOX_MAX].xyz);
    return eps_relative * norm3(high - low);
}

/* The oracle's two CULL tests (ALGORITHM.md 4, Oracle 1-2) for link s -> r with plane
 * tolerance eps: the sender on or behind the receiver's plane, or the receiver in (AR) or
 * behind (IV) the sender's. Shared by decide and the root round's root_flags. */
inline int culled(const Patch *s, const Patch *r, const float eps, const int method_iv)
{
    int cull = max_height(s, r->origin, r->normal, 0) <= eps;
    cull |= max_height(r, s->origin, s->normal, !method_iv) <= eps;
    return cull;
}

/* The oracle's decision for link (sender, receiver): CULL, FINAL or SPLIT_*.
 * eps_relative: the plane tolerance over the diagonal of the link's two faces (1e-5). */
inline char decide(SCENE_ARGS, int2 link, const float eps_relative, const float omega_bin,
                   const int method_iv)
{
    Patch s = patch_at(SCENE, link.x);
    Patch r = patch_at(SCENE, link.y);
    float eps = pair_eps(faces, node_ids[link.x].x, node_ids[link.y].x, eps_relative);
    int cull = culled(&s, &r, eps, method_iv);
    float3 d = s.centre - r.centre;
    float dist2 = dot3(d, d);
    float3 d_hat = d / sqrt(dist2);
    int split_s = solid_angle(s.area, s.normal, d_hat, dist2) > omega_bin && s.splittable;
    int split_r = solid_angle(r.area, r.normal, d_hat, dist2) > omega_bin && r.splittable;
    if (cull)
        return CULL;
    if (split_s && split_r)
        return SPLIT_BOTH;
    if (split_s)
        return SPLIT_SENDER;
    return split_r ? SPLIT_RECEIVER : FINAL;
}

/* Oracle: decision per queued link.
 * queue: int2 (count); decision: char (count), one of CULL, FINAL, SPLIT_*. */
__kernel void oracle(__global const int2 *queue, COUNT_ARGS, SCENE_ARGS,
                     const float eps_relative, const float omega_bin, const int method_iv,
                     __global char *decision)
{
    const int count = COUNT_OF();
    int gid = get_global_id(0);
    if (gid >= count)
        return;
    decision[gid] = decide(SCENE, queue[gid], eps_relative, omega_bin, method_iv);
}

/* The children of a link decided `code` (none for CULL and FINAL) written to out[0 ..). */
inline void write_children(char code, int2 link, __global const int *tree_offset,
                           const int num_faces, __global int2 *out)
{
    if (code == SPLIT_BOTH) {
        for (int qs = 0; qs < 4; ++qs) {
            int sender = child_index(tree_offset, num_faces, link.x, qs);
            for (int qr = 0; qr < 4; ++qr)
                out[4 * qs + qr] = (int2)(sender, child_index(tree_offset, num_faces, link.y, qr));
        }
    } else if (code == SPLIT_SENDER) {
        for (int q = 0; q < 4; ++q)
            out[q] = (int2)(child_index(tree_offset, num_faces, link.x, q), link.y);
    } else if (code == SPLIT_RECEIVER) {
        for (int q = 0; q < 4; ++q)
            out[q] = (int2)(link.x, child_index(tree_offset, num_faces, link.y, q));
    }
}

/* Sender and receiver face of root pair `pair` of the F (F - 1) ordered pairs of distinct
 * faces (framework/flow/roots.py): sender face p / (F - 1), receiver face p % (F - 1), plus one
 * from the sender on; long pair index (F (F - 1) passes 2^31 at 46,341 faces). */
inline int2 root_faces(const int num_faces, const long pair)
{
    long others = num_faces - 1;
    int s = (int)(pair / others), r = (int)(pair % others);
    if (r >= s)
        r += 1;
    return (int2)(s, r);
}

/* Root flags of pairs start .. start + count - 1: 1 where the root oracle does not cull the
 * pair's root link (culled on the two faces' root patches, decide's own arithmetic), else 0.
 * One work-item per pair; flags: char (count). */
__kernel void root_flags(SCENE_ARGS, const long start, const int count,
                         const float eps_relative, const int method_iv, __global char *flags)
{
    int gid = get_global_id(0);
    if (gid >= count)
        return;
    int2 f = root_faces(num_faces, start + gid);
    Patch s = patch_at(SCENE, tree_offset[f.x]);
    Patch r = patch_at(SCENE, tree_offset[f.y]);
    float eps = pair_eps(faces, f.x, f.y, eps_relative);
    flags[gid] = !culled(&s, &r, eps, method_iv);
}

/* Root links of pairs start .. start + count - 1 that root_flags kept, each at its slot of the
 * exclusive scan of the flags (slots: int (count + 1), the last the total): pair order, no
 * atomics. One work-item per pair (at least one); out: int2 (capacity); count_at, where not
 * NULL, gets the number of root links (0, and overflow raised where not NULL, past capacity). */
__kernel void root_links(__global const int *tree_offset, const int num_faces, const long start,
                         const int count, __global const char *flags,
                         __global const int *slots, const int capacity, __global int2 *out,
                         __global int *count_at, __global int *overflow)
{
    int gid = get_global_id(0);
    if (gid == 0 && count_at) {
        int total = slots[count];
        if (total > capacity && overflow)
            overflow[0] = 1;
        count_at[0] = total > capacity ? 0 : total;
    }
    if (gid >= count || !flags[gid] || slots[gid] >= capacity)
        return;
    int2 f = root_faces(num_faces, start + gid);
    out[slots[gid]] = (int2)(tree_offset[f.x], tree_offset[f.y]);
}

/* Refine: children of split links at their offsets, FINAL links appended to the output.
 * offsets: long (count + 1), exclusive scan of (children << 32 | final) per link;
 * next_queue: int2 (children total); links: int2, FINAL links go to links[first_final + ...]
 * (first_final: the host's value, or the device's at first_final_at where not NULL). */
__kernel void refine(__global const int2 *queue, COUNT_ARGS,
                     __global const char *decision, __global const long *offsets,
                     __global const int *tree_offset, const int num_faces,
                     __global int2 *next_queue, __global int2 *links,
                     const int first_final_host, __global const int *first_final_at)
{
    const int count = COUNT_OF();
    int gid = get_global_id(0);
    if (gid >= count)
        return;
    int first_final = first_final_at ? first_final_at[0] : first_final_host;
    char code = decision[gid];
    long offset = offsets[gid];
    int2 link = queue[gid];
    if (code == FINAL) {
        links[first_final + (int)(offset & 0xffffffffL)] = link;
        return;
    }
    write_children(code, link, tree_offset, num_faces, next_queue + (int)(offset >> 32));
}
