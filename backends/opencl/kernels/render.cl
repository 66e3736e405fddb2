/* Render (ALGORITHM.md section 7): per pixel, the nearest front-facing face or light, the tree
 * descent and Lout in the bin towards the camera; the tone map to 8 bits. Light per compact
 * patch p and front bin b lives at p * nb + b (nb = n/2) as float4 (RGB, 0). Requires
 * common.cl, patch.cl and ray.cl.
 *
 * Extra buffers:
 *   lights     float4 (NLt * 4): (origin, area), (u, 0), (v, 0), (radiance, 0) per light.
 *   first_child: int (NP) of the compact tree; compact: int (T). */

/* Deepest compact patch of face containing (a, b), descending from the face's root; -1 where
 * the face has no patch. *level gets the patch's level. */
inline int deepest_patch(__global const int *tree_offset, __global const int *compact,
                         __global const int *first_child, int face, float a, float b,
                         int *level)
{
    int p = compact[tree_offset[face]];
    *level = 0;
    while (p >= 0 && first_child[p] >= 0) {
        float scale = (float)(1 << (*level + 1));
        int qa = (int)fmin(floor(a * scale), scale - 1.0f) & 1;
        int qb = (int)fmin(floor(b * scale), scale - 1.0f) & 1;
        p = first_child[p] + qa + 2 * qb;
        ++*level;
    }
    return p;
}

/* Lout[patch, front] of `nb` stored bins a patch (n/2 dense, 1 sparse: one value a patch). */
inline float3 lookup(__global const float4 *exitant, int nb, int patch, int front)
{
    return patch >= 0 ? exitant[patch * nb + min(front, nb - 1)].xyz : (float3)(0.0f);
}

/* Bilinear interpolation between the centres of the 4 nearest cells of the hit leaf's level,
 * cells clamped to the face; each cell centre takes the deepest patch containing it. */
inline float3 smoothed(__global const int *tree_offset, __global const int *compact,
                       __global const int *first_child, __global const float4 *exitant,
                       int nb, int face, float a, float b, int level, int front)
{
    float cells = (float)(1 << level);
    float ca = a * cells - 0.5f, cb = b * cells - 0.5f;
    float ia = floor(ca), ib = floor(cb);
    float fa = ca - ia, fb = cb - ib;
    float3 total = (float3)(0.0f);
    for (int da = 0; da < 2; ++da) {
        for (int db = 0; db < 2; ++db) {
            float wa = da ? fa : 1.0f - fa, wb = db ? fb : 1.0f - fb;
            float sa = (clamp(ia + da, 0.0f, cells - 1.0f) + 0.5f) / cells;
            float sb = (clamp(ib + db, 0.0f, cells - 1.0f) + 0.5f) / cells;
            int cell_level;
            int patch = deepest_patch(tree_offset, compact, first_child, face, sa, sb,
                                      &cell_level);
            total += (wa * wb) * lookup(exitant, nb, patch, front);
        }
    }
    return total;
}

/* Nearest parallelogram of a table (stride floats4 each, origin/u/v first) whose front faces
 * the ray; returns its index or -1, with (t, a, b) of the hit. */
inline int nearest_hit(float3 start, float3 d, __global const float4 *table, int stride,
                       int count, float3 *hit)
{
    int best = -1;
    float best_t = INFINITY;
    for (int f = 0; f < count; ++f) {
        __global const float4 *item = table + stride * f;
        float facing;
        float3 tab = ray_parallelogram(start, d, item[0].xyz, item[1].xyz, item[2].xyz, &facing);
        if (facing < 0.0f && tab.x > 0.0f && in_unit_square(tab) && tab.x < best_t) {
            best = f;
            best_t = tab.x;
            *hit = tab;
        }
    }
    return best;
}

/* Render: per pixel, the nearest front-facing face (or light), tree descent and Lout in the
 * bin towards the camera. rays: float4 (pixels) unit directions; exitant: float4 (NP * nb),
 * nb the stored bins a patch (n/2 dense, 1 sparse); image: float4 (pixels). */
__kernel void render(__global const float4 *rays, const int num_pixels, const float px,
                     const float py, const float pz, SCENE_ARGS, __global const int *compact,
                     __global const int *first_child, __global const float4 *exitant,
                     const int nb, const int k, __global const float4 *lights,
                     const int num_lights, const int smooth, __global float4 *image)
{
    int gid = get_global_id(0);
    if (gid >= num_pixels)
        return;
    float3 start = (float3)(px, py, pz), d = rays[gid].xyz;
    float3 face_hit = (float3)(INFINITY, 0.0f, 0.0f), light_hit = face_hit;
    int face = nearest_hit(start, d, faces, FACE_STRIDE, num_faces, &face_hit);
    int light = nearest_hit(start, d, lights, 4, num_lights, &light_hit);
    float3 value = (float3)(0.0f);
    if (light >= 0 && light_hit.x < face_hit.x) {
        value = lights[4 * light + 3].xyz;
    } else if (face >= 0) {
        __global const float4 *f = faces + FACE_STRIDE * face;
        int front = front_bin(-d, f[4].xyz, f[5].xyz, f[3].xyz, k, 0.0f);
        int level;
        int patch = deepest_patch(tree_offset, compact, first_child, face, face_hit.y,
                                  face_hit.z, &level);
        if (patch >= 0)
            value = smooth ? smoothed(tree_offset, compact, first_child, exitant, nb, face,
                                      face_hit.y, face_hit.z, level, front)
                           : lookup(exitant, nb, patch, front);
    }
    image[gid] = (float4)(value, 0.0f);
}

/* Per pixel: round(255 clamp(exposure L, 0, 1)^(1/gamma)) of each channel to 8 bits, as the
   framework's tone_map does on the host (float32). */
__kernel void tone_map(__global const float4 *image, const int num_pixels, const float exposure,
                       const float inverse_gamma, __global uchar *pixels)
{
    int gid = get_global_id(0);
    if (gid >= num_pixels) return;
    float4 value = image[gid];
    float channel[3] = {value.x, value.y, value.z};
    for (int c = 0; c < 3; ++c) {
        float display = pow(clamp(exposure * channel[c], 0.0f, 1.0f), inverse_gamma);
        pixels[3 * gid + c] = (uchar)(int)(display * 255.0f + 0.5f);
    }
}
