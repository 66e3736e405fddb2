/* Bin encoding (ALGORITHM.md section 4): bin search, and recode with the clipped-polygon form
 * factor. One work-item per final link. Requires common.cl and patch.cl. */

/* Bin search in double (BIN_SEARCH_DOUBLE, devices with cl_khr_fp64): the centres, the
 * direction, its frame coordinates and atan2 from the float64 face records (faces64), in the
 * reference's operation order, so a direction within float32 rounding of a bin boundary gets the
 * reference's bin (no tolerance needed). It runs for the near-ties only: every link is searched
 * in float32 first, and one whose band, sector or kind lies within the float32 error bound of a
 * boundary is searched again in double (double atan2 is several times slower on CPU devices).
 * faces64: double4 (F * FACE64_STRIDE) per face: origin, u, v, normal, tangent, bitangent
 * (w = 0). */
#define FACE64_STRIDE 6
#ifdef BIN_SEARCH_DOUBLE
#pragma OPENCL EXTENSION cl_khr_fp64 : enable
#define FACES64_ARG __global const double4 *faces64
#define BIN_TYPE double
#define BIN_TYPE3 double3

inline double dot3_d(double3 a, double3 b) { return ((0.0 + a.x * b.x) + a.y * b.y) + a.z * b.z; }

/* Centre of the patch at a global TREE index: origin + a u + b v, a = (i + 1/2) / 2^level. */
inline double3 centre_d(FACES64_ARG, __global const int4 *node_ids, int index)
{
    int4 id = node_ids[index];
    __global const double4 *f = faces64 + FACE64_STRIDE * id.x;
    double size = 1.0 / (double)(1 << id.y);
    double a = ((double)id.z + 0.5) * size, b = ((double)id.w + 0.5) * size;
    return (f[0].xyz + a * f[1].xyz) + b * f[2].xyz;
}

/* Front bin of unit direction w in the frame of face `face` (rows 4, 5, 3: t, b, n). */
inline int front_bin_d(FACES64_ARG, int face, double3 w, int k)
{
    __global const double4 *f = faces64 + FACE64_STRIDE * face;
    double x = dot3_d(w, f[4].xyz), y = dot3_d(w, f[5].xyz);
    double z = fmax(dot3_d(w, f[3].xyz), 0.0);
    int iz = clamp((int)floor((z + 1.0) * (double)k), 0, 2 * k - 1);
    int ip = clamp((int)floor((atan2(y, x) + M_PI) * (double)k / M_PI), 0, 2 * k - 1);
    return (iz - k) * 2 * k + ip;
}

/* c_s - c_r of a link in double. */
inline double3 link_direction(FACES64_ARG, __global const int4 *node_ids, int2 link)
{
    return centre_d(faces64, node_ids, link.x) - centre_d(faces64, node_ids, link.y);
}

/* Bins and kind of a link in double (the exact search). */
inline void bin_search_d(FACES64_ARG, __global const int4 *node_ids, int2 link, int k,
                         int method_iv, int *fb_s, int *fb_r, char *kind)
{
    int face_s = node_ids[link.x].x, face_r = node_ids[link.y].x;
    double3 d = link_direction(faces64, node_ids, link);
    double3 w_hat = d / sqrt(dot3_d(d, d));
    *fb_r = front_bin_d(faces64, face_r, w_hat, k);
    int radiance = method_iv || dot3_d(faces64[FACE64_STRIDE * face_s + 3].xyz, -d) > 0.0;
    *kind = radiance ? RADIANCE : ANTIRADIANCE;
    *fb_s = front_bin_d(faces64, face_s, radiance ? -w_hat : w_hat, k);
}

/* Margin, in units of the float32 direction's rounding bound (direction_tolerance), within
 * which a float32 band, sector or kind counts as a possible near-tie and the link is searched
 * again in double. Wide: a false alarm costs one double search, a miss a wrong bin. */
#define NEAR_TIE_MARGIN 16.0f

inline int near_integer(float v, float bound) { return fabs(v - rint(v)) <= bound; }

/* Front bin in float32 (plain floor, no boundary rule); *near is set where the band or the
 * sector value lies within its error bound of an integer (a bin boundary), or the direction is
 * too close to the pole for its sector to be known. */
inline int front_bin_near(float3 w, float3 t, float3 b, float3 n, int k, float tol, int *near)
{
    float bound = NEAR_TIE_MARGIN * tol;
    float x = dot3(w, t), y = dot3(w, b);
    float z = fmax(dot3(w, n), 0.0f);
    float band = (z + 1.0f) * (float)k;
    float rho = sqrt(x * x + y * y);
    float sector = (fast_atan2(y, x) + M_PI_F) * (float)k / M_PI_F;
    *near |= near_integer(band, (float)k * bound) || rho <= bound
             || near_integer(sector, (float)k / M_PI_F * (bound / rho + 1e-6f));
    int iz = clamp((int)floor(band), 0, 2 * k - 1);
    return (iz - k) * 2 * k + clamp((int)floor(sector), 0, 2 * k - 1);
}
#else
#define FACES64_ARG __global const float4 *faces64
#endif

/* Bin search of one link: receiver front bin of w^ = (c_s - c_r)/|c_s - c_r|, kind, and sender
 * front bin of -w^ (RADIANCE) or +w^ (ANTIRADIANCE). Where BIN_SEARCH_DOUBLE is defined,
 * near-ties are searched again in double; otherwise (float32 only) directions within float32
 * rounding of a sector boundary count as on it, the rounding of the coordinates of the link's
 * two faces. s, r: the link's patches. */
inline void search_bins(__global const float4 *faces, FACES64_ARG,
                        __global const int4 *node_ids, int2 link, const Patch *s,
                        const Patch *r, const int k, const int method_iv, int *bin_s,
                        int *bin_r, char *code)
{
    int face_s = node_ids[link.x].x, face_r = node_ids[link.y].x;
    float3 d = s->centre - r->centre;
    float dist = norm3(d);
    float3 w_hat = d / dist;
    float tol = direction_tolerance(pair_scale(faces, face_s, face_r), dist);
#ifdef BIN_SEARCH_DOUBLE
    int near = 0;
    *bin_r = front_bin_near(w_hat, r->tangent, r->bitangent, r->normal, k, tol, &near);
    float facing = dot3(s->normal, -d);
    near |= !method_iv && fabs(facing) <= NEAR_TIE_MARGIN * tol * dist;
    int radiance = method_iv || facing > 0.0f;
    *code = radiance ? RADIANCE : ANTIRADIANCE;
    *bin_s = front_bin_near(radiance ? -w_hat : w_hat, s->tangent, s->bitangent, s->normal, k,
                            tol, &near);
    if (near)
        bin_search_d(faces64, node_ids, link, k, method_iv, bin_s, bin_r, code);
#else
    *bin_r = front_bin(w_hat, r->tangent, r->bitangent, r->normal, k, tol);
    int radiance = method_iv || dot3(s->normal, -d) > 0.0f;
    *code = radiance ? RADIANCE : ANTIRADIANCE;
    *bin_s = front_bin(radiance ? -w_hat : w_hat, s->tangent, s->bitangent, s->normal, k, tol);
#endif
}

/* search_bins of link `gid`, stored into fb_s, fb_r, kind at gid; returns its fb_r. */
inline int store_bins(__global const float4 *faces, FACES64_ARG, __global const int4 *node_ids,
                      int2 link, const Patch *s, const Patch *r, const int k,
                      const int method_iv, int gid, __global int *fb_s, __global int *fb_r,
                      __global char *kind)
{
    int bin_s, bin_r;
    char code;
    search_bins(faces, faces64, node_ids, link, s, r, k, method_iv, &bin_s, &bin_r, &code);
    fb_s[gid] = bin_s;
    fb_r[gid] = bin_r;
    kind[gid] = code;
    return bin_r;
}

/* Bin search per final link (search_bins). links: int2 (count); fb_s, fb_r: int (count);
 * kind: char (count). */
__kernel void bin_search(__global const int2 *links, COUNT_ARGS, SCENE_ARGS,
                         FACES64_ARG, const int k, const int method_iv, __global int *fb_s,
                         __global int *fb_r, __global char *kind)
{
    const int count = COUNT_OF();
    int gid = get_global_id(0);
    if (gid >= count)
        return;
    int2 link = links[gid];
    Patch s = patch_at(SCENE, link.x);
    Patch r = patch_at(SCENE, link.y);
    store_bins(faces, faces64, node_ids, link, &s, &r, k, method_iv, gid, fb_s, fb_r, kind);
}

/* Clip and Lambert sum, defined for float and (with cl_khr_fp64) double:
 *   clip_to_front_<T>: Sutherland-Hodgman clip of the quad p[0..3] to the half-space
 *     n . (x - c) >= 0, the kept vertices in order; returns their number (at most 8).
 *   lambert_sum_<T>: sum_i gamma_i n . normalize(R_i x R_i+1), R_i = v_i - c, and in
 *     *magnitude the sum of the terms' absolute values. */
#define DEFINE_FORM_FACTOR(T, T3, NAME, ATAN2)                                              \
inline T dot_##NAME(T3 a, T3 b) { return (((T)0 + a.x * b.x) + a.y * b.y) + a.z * b.z; }    \
inline int clip_to_front_##NAME(const T3 *p, T3 c, T3 n, T3 *out)                           \
{                                                                                           \
    int count = 0;                                                                          \
    for (int e = 0; e < 4; ++e) {                                                           \
        T3 a = p[e], b = p[(e + 1) & 3];                                                    \
        T h = dot_##NAME(a - c, n), h_next = dot_##NAME(b - c, n);                          \
        int inside = h >= 0, inside_next = h_next >= 0;                                     \
        if (inside)                                                                         \
            out[count++] = a;                                                               \
        if (inside != inside_next)                                                          \
            out[count++] = a + (h / (h - h_next)) * (b - a);                                \
    }                                                                                       \
    return count;                                                                           \
}                                                                                           \
inline T lambert_sum_##NAME(const T3 *v, int count, T3 c, T3 n, T *magnitude)               \
{                                                                                           \
    T total = 0, size = 0;                                                                  \
    for (int i = 0; i < count; ++i) {                                                       \
        T3 rel = v[i] - c, rel_next = v[i + 1 < count ? i + 1 : 0] - c;                     \
        T3 cr = (T3)(rel.y * rel_next.z - rel.z * rel_next.y,                               \
                     rel.z * rel_next.x - rel.x * rel_next.z,                               \
                     rel.x * rel_next.y - rel.y * rel_next.x);                              \
        T length = sqrt(dot_##NAME(cr, cr));                                                \
        if (length > 0) {                                                                   \
            T term = ATAN2(length, dot_##NAME(rel, rel_next)) * dot_##NAME(cr, n) / length; \
            total += term;                                                                  \
            size += fabs(term);                                                             \
        }                                                                                   \
    }                                                                                       \
    *magnitude = size;                                                                      \
    return total;                                                                           \
}

DEFINE_FORM_FACTOR(float, float3, f, fast_atan2)

/* Lambert's sum cancels heavily for slivers clipped near the receiver's plane (terms of order
 * 0.1, sums of order 1e-5), where float32 terms carry errors of several percent. A sum whose
 * terms' magnitude exceeds ILL_CONDITIONED times its value is evaluated again in double
 * (FORM_FACTOR_DOUBLE, devices with cl_khr_fp64), from the same float32 geometry; the float32
 * result is then within about 1e-5 relative. */
#define ILL_CONDITIONED 64.0f
#ifdef FORM_FACTOR_DOUBLE
#pragma OPENCL EXTENSION cl_khr_fp64 : enable
DEFINE_FORM_FACTOR(double, double3, d, atan2)

inline float form_factor_double(const float3 *corner, float3 centre, float3 normal)
{
    double3 p[4], v[8];
    for (int i = 0; i < 4; ++i)
        p[i] = convert_double3(corner[i]);
    double3 c = convert_double3(centre), n = convert_double3(normal);
    int count = clip_to_front_d(p, c, n, v);
    double magnitude;
    double total = count >= 3 ? lambert_sum_d(v, count, c, n, &magnitude) : 0.0;
    return (float)(fabs(total) / (2.0 * M_PI));
}
#endif

/* Point-to-polygon form factor (Lambert), no visibility, from the point c with normal n to the
 * quad p clipped to c's front half-space: |sum_i gamma_i n . normalize(R_i x R_i+1)| / (2 pi);
 * 0 when fewer than 3 vertices survive the clip. */
inline float form_factor(const float3 *corner, float3 centre, float3 normal)
{
    float3 v[8];
    int count = clip_to_front_f(corner, centre, normal, v);
    if (count < 3)
        return 0.0f;
    float magnitude;
    float total = lambert_sum_f(v, count, centre, normal, &magnitude);
#ifdef FORM_FACTOR_DOUBLE
    if (magnitude > ILL_CONDITIONED * fabs(total))
        return form_factor_double(corner, centre, normal);
#endif
    return fabs(total) / (2.0f * M_PI_F);
}

/* The recoded weight of a link s -> r whose receiver front bin has cosine weight `cosine`:
 * pi F / C_fb (AR), max(1, pi F / C_fb) (IV). */
inline float link_weight(const Patch *s, const Patch *r, float cosine, int method_iv)
{
    float ratio = M_PI_F * form_factor(s->corner, r->centre, r->normal) / cosine;
    return method_iv ? fmax(1.0f, ratio) : ratio;
}

/* |c_s - c_r| of a link: from the float64 centres where BIN_SEARCH_DOUBLE is defined (the
 * bin search's own direction), else from the float32 ones. */
inline float link_distance(FACES64_ARG, __global const int4 *node_ids, int2 link,
                           const Patch *s, const Patch *r)
{
#ifdef BIN_SEARCH_DOUBLE
    double3 d = link_direction(faces64, node_ids, link);
    return (float)sqrt(dot3_d(d, d));
#else
    return norm3(s->centre - r->centre);
#endif
}

/* Recode: bins of the compact tree, weight and distance of every final link, from the bin
 * search's fb_s and fb_r, or where fb_s is NULL (AR's fused path) from its own search_bins,
 * whose kind it then writes (kind is not read or written otherwise).
 * compact: int (T); cosine_weight: float (n/2); fb_s, fb_r: int (count) or NULL; kind: char
 * (count); src, dst, sender: int (count) (sender is the sender's compact index, for the IV tie
 * rule); weight, dist: float (count) (link_distance). */
__kernel void recode_links(__global const int2 *links, COUNT_ARGS, SCENE_ARGS,
                           FACES64_ARG, __global const int *compact, const int front_bins,
                           __global const float *cosine_weight, const int method_iv,
                           const int k, __global const int *fb_s, __global const int *fb_r,
                           __global char *kind, __global int *src, __global int *dst,
                           __global int *sender, __global float *weight, __global float *dist)
{
    const int count = COUNT_OF();
    int gid = get_global_id(0);
    if (gid >= count)
        return;
    int2 link = links[gid];
    Patch s = patch_at(SCENE, link.x);
    Patch r = patch_at(SCENE, link.y);
    int bin_s, bin_r;
    if (fb_s) {
        bin_s = fb_s[gid];
        bin_r = fb_r[gid];
    } else {
        char code;
        search_bins(faces, faces64, node_ids, link, &s, &r, k, method_iv, &bin_s, &bin_r,
                    &code);
        kind[gid] = code;
    }
    int s_idx = compact[link.x];
    src[gid] = s_idx * front_bins + bin_s;
    dst[gid] = compact[link.y] * front_bins + bin_r;
    sender[gid] = s_idx;
    weight[gid] = link_weight(&s, &r, cosine_weight[bin_r], method_iv);
    dist[gid] = link_distance(faces64, node_ids, link, &s, &r);
}

/* IV, after the reduction: recodes the kept links only, one work-item per kept link, from the
 * bins and keys its final link kept (reduce.cl's link_keys); the form factor of a dropped link
 * is never computed. kept: int (count), indices into the final links; fb_s, fb_r, kind, dst,
 * sender, dist: per final link; the outputs src, dst_out, kind_out, sender_out, weight,
 * dist_out: (count), the kept links in the order of `kept`. */
__kernel void recode_kept(__global const int *kept, COUNT_ARGS, __global const int2 *links,
                          SCENE_ARGS, __global const int *compact, const int front_bins,
                          __global const float *cosine_weight, __global const int *fb_s,
                          __global const int *fb_r, __global const char *kind,
                          __global const int *dst, __global const int *sender,
                          __global const float *dist, __global int *src,
                          __global int *dst_out, __global char *kind_out,
                          __global int *sender_out, __global float *weight,
                          __global float *dist_out)
{
    const int count = COUNT_OF();
    int gid = get_global_id(0);
    if (gid >= count)
        return;
    int at = kept[gid];
    int2 link = links[at];
    Patch s = patch_at(SCENE, link.x);
    Patch r = patch_at(SCENE, link.y);
    src[gid] = sender[at] * front_bins + fb_s[at];
    dst_out[gid] = dst[at];
    kind_out[gid] = kind[at];
    sender_out[gid] = sender[at];
    weight[gid] = link_weight(&s, &r, cosine_weight[fb_r[at]], 1);
    dist_out[gid] = dist[at];
}
