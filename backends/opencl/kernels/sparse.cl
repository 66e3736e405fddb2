/* The sparse light storage's gather and relay (docs/spec-choices.md, "Sparse light storage"),
 * one work-item per link, patch or relay triple. Lout, E_direct and the irradiance are one
 * float4 (RGB, 0) a compact patch; AR's G one float4 a received bin, Lin_prev one a sender bin
 * (their slots in the layout resolved on the host, framework.flow.sparse_layout). Push, local
 * and pull are light.cl's level and per-patch kernels on one bin a patch. Requires common.cl
 * and atomics.cl.
 *
 * Layout buffers (int unless said), NL links, R received bins, S sender bins, P relay triples:
 *   link_received (NL): each link's slot in G;  link_sender (NL): its slot in Lin_prev, -1
 *   for RADIANCE links;  received (R): the received bins' keys p * nb + b, sorted;
 *   patch_received (NP + 1): patch p's received slots are patch_received[p] .. [p + 1] - 1;
 *   relay_received, relay_sender (P), relay_factor float (P);  replaced (NL): IV, the link
 *   each link replaces in its bin on the way down, -1 none, SPARSE_LOSER where it never
 *   carries light. */

#define SPARSE_LOSER (-2)

/* out[slot] += value (RGB) by float atomic adds. out: float4 (any length covering slot). */
inline void atomic_add_rgb(__global float *out, int slot, float4 value)
{
    __global float *to = out + 4 * slot;
    atomic_add_float(to, value.x);
    atomic_add_float(to + 1, value.y);
    atomic_add_float(to + 2, value.z);
}

/* AR: G[link_received] += w Lout[sender patch] (RADIANCE) or -w Lin_prev[link_sender]
 * (ANTIRADIANCE). gathered must be zero first. sender: int (count) compact patch of s;
 * kind: char (count); weight: float (count); exitant: float4 (NP); antiradiance: float4 (S);
 * gathered: float4 (R). */
__kernel void sparse_gather_ar(__global const int *sender, __global const char *kind,
                               __global const float *weight, const int count,
                               __global const int *link_received,
                               __global const int *link_sender,
                               __global const float4 *exitant,
                               __global const float4 *antiradiance, __global float *gathered)
{
    int gid = get_global_id(0);
    if (gid >= count)
        return;
    float4 value = kind[gid] == RADIANCE ? exitant[sender[gid]]
                                         : -antiradiance[link_sender[gid]];
    atomic_add_rgb(gathered, link_received[gid], weight[gid] * value);
}

/* AR: e[p] = sum of C_b G[r] over patch p's received slots (a segmented sum over the sorted
 * keys: every patch is written, no atomics). cosine_weight: float (nb); irradiance: float4
 * (NP). */
__kernel void sparse_received_irradiance(__global const int *received,
                                         __global const int *patch_received,
                                         const int num_patches, const int nb,
                                         __global const float4 *gathered,
                                         __global const float *cosine_weight,
                                         __global float4 *irradiance)
{
    int p = get_global_id(0);
    if (p >= num_patches)
        return;
    float4 total = (float4)(0.0f);
    for (int r = patch_received[p]; r < patch_received[p + 1]; ++r)
        total += cosine_weight[received[r] % nb] * gathered[r];
    irradiance[p] = total;
}

/* IV: per winning link k, d[receiver patch] += C_b (w_k Lout[s_k] - w_r Lout[s_r]), r the
 * link it replaces (none: 0). irradiance must be zero first. dst: int (count) receiver bin
 * keys; exitant, irradiance: float4 (NP). */
__kernel void sparse_gather_iv(__global const int *sender, __global const int *dst,
                               __global const float *weight, const int count,
                               __global const int *replaced,
                               __global const float *cosine_weight, const int nb,
                               __global const float4 *exitant, __global float *irradiance)
{
    int gid = get_global_id(0);
    if (gid >= count)
        return;
    int before = replaced[gid];
    if (before == SPARSE_LOSER)
        return;
    float4 value = weight[gid] * exitant[sender[gid]];
    if (before >= 0)
        value -= weight[before] * exitant[sender[before]];
    int to = dst[gid];
    atomic_add_rgb(irradiance, to / nb, cosine_weight[to % nb] * value);
}

/* AR pull: Lin_prev[relay_sender] += relay_factor G[relay_received], per triple.
 * antiradiance must be zero first. gathered: float4 (R); antiradiance: float4 (S). */
__kernel void sparse_relay(__global const int *relay_received, __global const int *relay_sender,
                           __global const float *relay_factor, const int count,
                           __global const float4 *gathered, __global float *antiradiance)
{
    int gid = get_global_id(0);
    if (gid >= count)
        return;
    atomic_add_rgb(antiradiance, relay_sender[gid],
                   relay_factor[gid] * gathered[relay_received[gid]]);
}
