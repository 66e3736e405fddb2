/* Light transport (ALGORITHM.md sections 5-6): direct light, local, pull, push, gather.
 * Light per compact patch p and front bin b lives at p * nb + b (nb = n/2) as float4 (RGB, 0).
 * Requires common.cl, patch.cl, ray.cl and atomics.cl.
 *
 * Extra buffers:
 *   materials  float4 (F * 2): (albedo, 0), (emission, 0) per face.
 *   lights     float4 (NLt * 4): (origin, area), (u, 0), (v, 0), (radiance, 0) per light;
 *              a light emits on the side of u x v.
 *   key, first_child: int (NP) of the compact tree. */

#define SHADOW_OFFSET 1e-5f     /* m, along the receiver normal */
#define SAMPLES_PER_SIDE 4

/* Whether the open segment start -> end crosses a face, from either side. */
inline int segment_blocked(float3 start, float3 end, __global const float4 *faces,
                           const int num_faces)
{
    float3 d = end - start;
    for (int f = 0; f < num_faces; ++f) {
        __global const float4 *face = faces + FACE_STRIDE * f;
        float facing;
        float3 tab = ray_parallelogram(start, d, face[0].xyz, face[1].xyz, face[2].xyz, &facing);
        if (tab.x > 0.0f && tab.x < 1.0f && in_unit_square(tab))
            return 1;
    }
    return 0;
}

/* The sum of part over the lanes work-items of a patch (consecutive work-items; lanes a power
 * of two dividing the work-group size), for every one of them. scratch: local float4 (the
 * work-group size). Every work-item of the group must call it (it has barriers), so callers
 * return only after it; with one lane it returns part at once. */
inline float3 lanes_sum(float3 part, __local float4 *scratch, const int lanes)
{
    if (lanes == 1)
        return part;
    const int lid = get_local_id(0), lane = lid % lanes;
    scratch[lid] = (float4)(part, 0.0f);
    barrier(CLK_LOCAL_MEM_FENCE);
    for (int step = lanes / 2; step > 0; step /= 2) {
        if (lane < step)
            scratch[lid] += scratch[lid + step];
        barrier(CLK_LOCAL_MEM_FENCE);
    }
    return scratch[lid - lane].xyz;
}

/* E from light sample s (of 4 x 4 per light) at the point centre (normal n), visibility from
 * start. */
inline float3 sample_irradiance(__global const float4 *light, const int s, float3 centre,
                                float3 n, float3 start, __global const float4 *faces,
                                const int num_faces)
{
    float3 u = light[1].xyz, v = light[2].xyz;
    float3 light_normal = normalize(cross3(u, v));
    float area = light[0].w / (float)(SAMPLES_PER_SIDE * SAMPLES_PER_SIDE);
    float a = ((float)(s / SAMPLES_PER_SIDE) + 0.5f) / SAMPLES_PER_SIDE;
    float b = ((float)(s % SAMPLES_PER_SIDE) + 0.5f) / SAMPLES_PER_SIDE;
    float3 y = light[0].xyz + a * u + b * v;
    float3 offset = y - centre;
    float dist2 = dot3(offset, offset);
    float3 w = offset / sqrt(dist2);
    float geometric = fmax(0.0f, dot3(w, n)) * fmax(0.0f, -dot3(w, light_normal)) / dist2 * area;
    if (geometric > 0.0f && !segment_blocked(start, y, faces, num_faces))
        return geometric * light[3].xyz;
    return (float3)(0.0f);
}

/* E_direct at the centre of every compact leaf from 4 x 4 samples of every light (section 6);
 * zero at inner patches. lanes work-items per patch share its (light, sample) pairs (see
 * lanes_sum). direct: float4 (NP); NP the count (COUNT_ARGS). */
__kernel void direct_light(__global const int *key, __global const int *first_child,
                           COUNT_ARGS, SCENE_ARGS, __global const float4 *lights,
                           const int num_lights, __global float4 *direct, const int lanes,
                           __local float4 *scratch)
{
    const int p = get_global_id(0) / lanes, lane = get_global_id(0) % lanes;
    const int num_patches = COUNT_OF();
    const int leaf = p < num_patches && first_child[p] < 0;
    float3 part = (float3)(0.0f);
    if (leaf) {
        Patch r = patch_at(SCENE, key[p]);
        float3 start = r.centre + SHADOW_OFFSET * r.normal;
        const int samples = SAMPLES_PER_SIDE * SAMPLES_PER_SIDE;
        for (int pair = lane; pair < num_lights * samples; pair += lanes)
            part += sample_irradiance(lights + 4 * (pair / samples), pair % samples, r.centre,
                                      r.normal, start, faces, num_faces);
    }
    float3 irradiance = lanes_sum(part, scratch, lanes);
    if (p < num_patches && lane == 0)
        direct[p] = (float4)(irradiance, 0.0f);
}

/* Local pass at the leaves: Lout = Le + rho (E_direct + sum_b C_b Lin) / pi in every bin
 * (the sum is left out when use_incident is 0, at the start of a frame). lanes work-items per
 * leaf sum every lanes-th bin and write them, side by side (see lanes_sum). NP is the count
 * (COUNT_ARGS): the fast path launches a room of patches and keeps NP on the device.
 * incident, exitant: float4 (NP * nb); direct: float4 (NP); cosine_weight: float (nb). */
__kernel void local_light(__global const int *key, __global const int *first_child,
                          COUNT_ARGS, __global const int *tree_offset,
                          const int num_faces, __global const float4 *materials, const int nb,
                          __global const float *cosine_weight, __global const float4 *incident,
                          const int use_incident, __global const float4 *direct,
                          __global float4 *exitant, const int lanes, __local float4 *scratch)
{
    const int p = get_global_id(0) / lanes, lane = get_global_id(0) % lanes;
    const int leaf = p < COUNT_OF() && first_child[p] < 0;
    float3 part = (float3)(0.0f);
    if (leaf && use_incident)
        for (int b = lane; b < nb; b += lanes)
            part += cosine_weight[b] * incident[p * nb + b].xyz;
    float3 irradiance = lanes_sum(part, scratch, lanes);
    if (!leaf)
        return;
    irradiance += direct[p].xyz;
    int face = face_of(tree_offset, num_faces, key[p]);
    float3 value = materials[2 * face + 1].xyz + materials[2 * face].xyz * irradiance / M_PI_F;
    float4 out = (float4)(value, 0.0f);
    for (int b = lane; b < nb; b += lanes)
        exitant[p * nb + b] = out;
}

inline float4 mean4(__global const float4 *x, int first, int nb, int b)
{
    return (((x[first * nb + b] + x[(first + 1) * nb + b]) + x[(first + 2) * nb + b])
            + x[(first + 3) * nb + b]) * 0.25f;
}

/* The inner patches of level `level` are parents[list_start .. list_start + count), count =
 * counters[level] (inner_level_counts wrote it) and list_start the counts of the levels above
 * it. A launch sized to a room of at least count * nb work-items reads its level's size here,
 * so that a recorded bounce replays on another frame's tree. */
inline int list_start(__global const int *counters, int level)
{
    int start = 0;
    for (int l = 0; l < level; ++l)
        start += counters[l];
    return start;
}

/* Pull, one level: every listed parent's Lout (and Lin when pull_incident) becomes the mean of
 * its 4 children. One work-item per (parent, bin). */
__kernel void pull_level(__global const int *parents, __global const int *counters,
                         const int level,
                         __global const int *first_child, const int nb,
                         __global float4 *exitant, __global float4 *incident,
                         const int pull_incident)
{
    int gid = get_global_id(0);
    if (gid >= counters[level] * nb)
        return;
    int p = parents[list_start(counters, level) + gid / nb], b = gid % nb;
    int first = first_child[p];
    exitant[p * nb + b] = mean4(exitant, first, nb, b);
    if (pull_incident)
        incident[p * nb + b] = mean4(incident, first, nb, b);
}

/* Push, one level, Antiradiance: Lin[child] += Lin[parent]. */
__kernel void push_level_ar(__global const int *parents, __global const int *counters,
                            const int level,
                            __global const int *first_child, const int nb,
                            __global float4 *incident)
{
    int gid = get_global_id(0);
    if (gid >= counters[level] * nb)
        return;
    int p = parents[list_start(counters, level) + gid / nb], b = gid % nb;
    int first = first_child[p];
    float4 value = incident[p * nb + b];
    for (int q = 0; q < 4; ++q)
        incident[(first + q) * nb + b] += value;
}

/* Push, one level, Implicit Visibility: a child bin takes the parent's Lin and dmin where the
 * parent's link is shorter. dmin: float (NP * nb). */
__kernel void push_level_iv(__global const int *parents, __global const int *counters,
                            const int level,
                            __global const int *first_child, const int nb,
                            __global float4 *incident, __global float *dmin)
{
    int gid = get_global_id(0);
    if (gid >= counters[level] * nb)
        return;
    int p = parents[list_start(counters, level) + gid / nb], b = gid % nb;
    int first = first_child[p];
    float d = dmin[p * nb + b];
    float4 value = incident[p * nb + b];
    for (int q = 0; q < 4; ++q) {
        int child = (first + q) * nb + b;
        if (d < dmin[child]) {
            incident[child] = value;
            dmin[child] = d;
        }
    }
}

/* Gather, Antiradiance: Lin[dst] += w Lout[src] (RADIANCE) or -w Lin_prev[src]
 * (ANTIRADIANCE), by float atomic adds. incident must be zero first.
 * src, dst: int (count); kind: char (count); weight: float (count). */
__kernel void gather_ar(__global const int *src, __global const int *dst,
                        __global const char *kind, __global const float *weight,
                        COUNT_ARGS, __global const float4 *exitant,
                        __global const float4 *incident_prev, __global float *incident)
{
    int gid = get_global_id(0);
    if (gid >= COUNT_OF())
        return;
    int from = src[gid];
    float4 value = kind[gid] == RADIANCE ? weight[gid] * exitant[from]
                                         : weight[gid] * -incident_prev[from];
    __global float *to = incident + 4 * dst[gid];
    atomic_add_float(to, value.x);
    atomic_add_float(to + 1, value.y);
    atomic_add_float(to + 2, value.z);
}

/* Gather, Implicit Visibility: one link per bin, Lin[dst] = w Lout[src], dmin[dst] = dist.
 * incident must be zero and dmin +inf first. dist: float (count). */
__kernel void gather_iv(__global const int *src, __global const int *dst,
                        __global const float *weight, __global const float *dist,
                        COUNT_ARGS, __global const float4 *exitant,
                        __global float4 *incident, __global float *dmin)
{
    int gid = get_global_id(0);
    if (gid >= COUNT_OF())
        return;
    int to = dst[gid];
    incident[to] = weight[gid] * exitant[src[gid]];
    dmin[to] = dist[gid];
}

/* ----- the inner patches of every level (init_light's level lists) -------------------------
 * counters: int (2 depth), zero first: counts[l] = counters[l], cursors at counters[depth + l].
 * Each work-group counts in local memory (local_counts: local int (depth)) and adds to the
 * global counter once per level, so that a few global counters do not take every atomic. */

/* Whether patch p is an inner patch (has children) of a level within [0, depth). */
inline int inner_patch(__global const int *level, __global const int *first_child, int p,
                       int num_patches, int depth)
{
    return p < num_patches && first_child[p] >= 0 && level[p] >= 0 && level[p] < depth;
}

/* counts[l] = the inner patches of level l. */
__kernel void inner_level_counts(__global const int *level, __global const int *first_child,
                                 COUNT_ARGS, const int depth,
                                 __global int *counters, __local int *local_counts)
{
    const int p = get_global_id(0), lid = get_local_id(0), size = get_local_size(0);
    const int num_patches = COUNT_OF();
    for (int l = lid; l < depth; l += size)
        local_counts[l] = 0;
    barrier(CLK_LOCAL_MEM_FENCE);
    if (inner_patch(level, first_child, p, num_patches, depth))
        atomic_inc(&local_counts[level[p]]);
    barrier(CLK_LOCAL_MEM_FENCE);
    for (int l = lid; l < depth; l += size)
        if (local_counts[l])
            atomic_add(&counters[l], local_counts[l]);
}

/* Every inner patch p of level l is written to parents[list_start(l) + slot], its slot taken
 * from the level's cursor (the order within a level is the atomics'). local_slots: local int
 * (2 depth), the group's counts and then its first slot per level. */
__kernel void inner_level_write(__global const int *level, __global const int *first_child,
                                COUNT_ARGS, const int depth,
                                __global int *counters, __global int *parents,
                                __local int *local_slots)
{
    const int p = get_global_id(0), lid = get_local_id(0), size = get_local_size(0);
    const int num_patches = COUNT_OF();
    for (int l = lid; l < depth; l += size)
        local_slots[l] = 0;
    barrier(CLK_LOCAL_MEM_FENCE);
    const int inner = inner_patch(level, first_child, p, num_patches, depth);
    const int l = inner ? level[p] : 0;
    const int slot = inner ? atomic_inc(&local_slots[l]) : 0;
    barrier(CLK_LOCAL_MEM_FENCE);
    for (int k = lid; k < depth; k += size)
        local_slots[depth + k] = local_slots[k] == 0 ? 0
            : list_start(counters, k) + atomic_add(&counters[depth + k], local_slots[k]);
    barrier(CLK_LOCAL_MEM_FENCE);
    if (inner)
        parents[local_slots[depth + l] + slot] = p;
}
