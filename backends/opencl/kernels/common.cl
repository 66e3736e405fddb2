/* Shared definitions of the linkbench OpenCL kernels (OpenCL C 1.2, float32).
 *
 * Scene buffers, passed to every kernel as SCENE_ARGS:
 *   faces        float4 (F * FACE_STRIDE), per face: (origin, area), (u, 0), (v, 0), (n, 0),
 *                (t, 0), (b, 0) with the local frame t = normalize(u), b = n x t.
 *   tree_offset  int (F + 1), first global TREE index of each face; tree_offset[F] = TREE size.
 *   face_levels  int (F), deepest level L_f of each face.
 *   node_ids     int4 (T), (face, level, i, j) of every TREE node (kernel node_ids).
 *   num_faces    F.
 *
 * Products are not contracted into fused multiply-adds, so every device rounds the same way,
 * and dot products are summed as in the float64 reference (dot3).
 */
#pragma OPENCL FP_CONTRACT OFF

#define FACE_STRIDE 6
#define SCENE_ARGS __global const float4 *faces, __global const int *tree_offset, \
                   __global const int *face_levels, __global const int4 *node_ids, \
                   const int num_faces
#define SCENE faces, tree_offset, face_levels, node_ids, num_faces

/* Oracle decisions; the same codes as the reference backend. */
#define CULL 0
#define FINAL 1
#define SPLIT_SENDER 2
#define SPLIT_RECEIVER 3
#define SPLIT_BOTH 4

#define RADIANCE 0
#define ANTIRADIANCE 1

/* Summed from +0 in order x, y, z, as NumPy's einsum does: a sum of zero products is +0. */
inline float dot3(float3 a, float3 b) { return ((0.0f + a.x * b.x) + a.y * b.y) + a.z * b.z; }

inline float3 cross3(float3 a, float3 b)
{
    return (float3)(a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x);
}

inline float norm3(float3 a) { return sqrt(dot3(a, a)); }

/* First perfect-tree index of a level within a face: (4^l - 1) / 3. */
inline long level_start(int level) { return ((1L << (2 * level)) - 1) / 3; }

/* Level of local perfect-tree index t: the largest l with level_start(l) <= t. */
inline int level_of(int t)
{
    int level = 0;
    while (level_start(level + 1) <= (long)t)
        ++level;
    return level;
}

/* Face of a global TREE index: the largest f with tree_offset[f] <= index (binary search). */
inline int face_of(__global const int *tree_offset, int num_faces, int index)
{
    int lo = 0, hi = num_faces - 1;
    while (lo < hi) {
        int mid = (lo + hi + 1) >> 1;
        if (tree_offset[mid] <= index)
            lo = mid;
        else
            hi = mid - 1;
    }
    return lo;
}

/* Gathers the even bits of a Morton code (bit 2k goes to bit k). */
inline uint even_bits(uint x)
{
    x &= 0x55555555u;
    x = (x | (x >> 1)) & 0x33333333u;
    x = (x | (x >> 2)) & 0x0f0f0f0fu;
    x = (x | (x >> 4)) & 0x00ff00ffu;
    x = (x | (x >> 8)) & 0x0000ffffu;
    return x;
}

/* Global TREE index of child q (0..3) of a patch: offset + 4 t + 1 + q. */
inline int child_index(__global const int *tree_offset, int num_faces, int index, int q)
{
    int base = tree_offset[face_of(tree_offset, num_faces, index)];
    return base + 4 * (index - base) + 1 + q;
}

typedef struct {
    int face;
    int level;
    int i;
    int j;
    int t;          /* local perfect-tree index */
} PatchId;

inline PatchId patch_id(__global const int *tree_offset, int num_faces, int index)
{
    PatchId id;
    id.face = face_of(tree_offset, num_faces, index);
    id.t = index - tree_offset[id.face];
    id.level = level_of(id.t);
    uint code = (uint)(id.t - (int)level_start(id.level));
    id.i = (int)even_bits(code);
    id.j = (int)even_bits(code >> 1);
    return id;
}

typedef struct {
    float3 corner[4];   /* (i, j), (i+1, j), (i+1, j+1), (i, j+1) */
    float3 centre;
    float3 origin;      /* of the face */
    float3 normal;
    float3 tangent;
    float3 bitangent;
    float area;
    int splittable;     /* level < L_f */
} Patch;

inline float3 face_point(float3 origin, float3 u, float3 v, float a, float b)
{
    return origin + a * u + b * v;
}

/* Geometry of the patch at a global TREE index (ALGORITHM.md section 2). */
inline Patch patch_at(SCENE_ARGS, int index)
{
    int4 id = node_ids[index];     /* face, level, i, j */
    __global const float4 *f = faces + FACE_STRIDE * id.x;
    Patch p;
    float size = 1.0f / (float)(1 << id.y);
    float3 origin = f[0].xyz, u = f[1].xyz, v = f[2].xyz;
    float a0 = (float)id.z * size, a1 = (float)(id.z + 1) * size;
    float b0 = (float)id.w * size, b1 = (float)(id.w + 1) * size;
    p.corner[0] = face_point(origin, u, v, a0, b0);
    p.corner[1] = face_point(origin, u, v, a1, b0);
    p.corner[2] = face_point(origin, u, v, a1, b1);
    p.corner[3] = face_point(origin, u, v, a0, b1);
    p.centre = face_point(origin, u, v, ((float)id.z + 0.5f) * size, ((float)id.w + 0.5f) * size);
    p.origin = origin;
    p.normal = f[3].xyz;
    p.tangent = f[4].xyz;
    p.bitangent = f[5].xyz;
    p.area = f[0].w * size * size;
    p.splittable = id.y < face_levels[id.x];
    return p;
}

/* Eighths of pi of atan2(y, x) + pi where the angle is a multiple of pi/4 to within `tol`
 * (axes and diagonals of the local frame), else -1. Such directions are frequent between
 * patches of axis-aligned or mutually aligned faces: they lie on sector boundaries in exact
 * arithmetic, where the float64 reference computes exact zeros and equal components more often
 * than float32 does. They get the bin of the exact value, the upper sector. dot3 never returns
 * -0, so y = 0 with x < 0 is phi = +pi. */
inline int boundary_eighths(float x, float y, float tol)
{
    float ax = fabs(x), ay = fabs(y);
    if (ay <= tol)
        return x > tol || ax <= tol ? 8 : 16;
    if (ax <= tol)
        return y > 0.0f ? 12 : 4;
    if (fabs(ax - ay) <= tol) {
        if (x > 0.0f)
            return y > 0.0f ? 10 : 6;
        return y > 0.0f ? 14 : 2;
    }
    return -1;
}

/* atan(a) for a >= 0 (Cephes atanf: reduction by tan(pi/8) and tan(3pi/8), then a degree-9
 * odd polynomial; about 2e-7 relative error). Branch-free, so it vectorises on CPU devices, where
 * the library atan2 is several times slower. */
inline float atan_nonnegative(float a)
{
    int big = a > 2.414213562373095f;
    int mid = !big && a > 0.4142135623730950f;
    float base = big ? M_PI_2_F : (mid ? M_PI_4_F : 0.0f);
    float x = big ? -1.0f / a : (mid ? (a - 1.0f) / (a + 1.0f) : a);
    float z = x * x;
    return base + ((((8.05374449538e-2f * z - 1.38776856032e-1f) * z + 1.99777106478e-1f) * z
                    - 3.33329491539e-1f) * z * x + x);
}

/* atan2(y, x) in [-pi, pi] with the C99 signs of zeros; atan2(0, 0) = 0. */
inline float fast_atan2(float y, float x)
{
    float ax = fabs(x), ay = fabs(y);
    float ratio = ay <= ax ? (ax > 0.0f ? ay / ax : 0.0f) : ax / ay;
    float angle = atan_nonnegative(ratio);
    angle = ay <= ax ? angle : M_PI_2_F - angle;
    angle = signbit(x) ? M_PI_F - angle : angle;
    return signbit(y) ? -angle : angle;
}

/* Sector ip in [0, 2k) of phi = atan2(y, x) (equal sectors of phi). */
inline int sector_of(float x, float y, int k, float tol)
{
    int eighths = boundary_eighths(x, y, tol);
    if (eighths >= 0)
        return min(eighths * k / 8, 2 * k - 1);
    float v = (fast_atan2(y, x) + M_PI_F) * (float)k / M_PI_F;
    return clamp((int)floor(v), 0, 2 * k - 1);
}

/* Front bin fb in [0, n/2) of a unit direction in the frame (t, b, n); z is clamped to >= 0.
 * Frame coordinates within `tol` of a sector boundary count as on it (see boundary_eighths). */
inline int front_bin(float3 w, float3 t, float3 b, float3 n, int k, float tol)
{
    float x = dot3(w, t);
    float y = dot3(w, b);
    float z = fmax(dot3(w, n), 0.0f);
    int iz = clamp((int)floor((z + 1.0f) * (float)k), 0, 2 * k - 1);
    return (iz - k) * 2 * k + sector_of(x, y, k, tol);
}

/* Rounding bound of the frame coordinates of the direction between two patch centres at
 * distance dist in a scene whose coordinates are at most `scale` in magnitude: the centres'
 * float32 rounding, divided by the distance, plus that of the frame. */
inline float direction_tolerance(float scale, float dist)
{
    return 4.0f * FLT_EPSILON * (1.0f + scale / dist);
}

/* The (face, level, i, j) table of the TREE nodes, made once per upload, so that patch
 * geometry needs no search. node_ids: int4 (tree_size). */
__kernel void node_ids(__global const int *tree_offset, const int num_faces,
                       const int tree_size, __global int4 *ids)
{
    int index = get_global_id(0);
    if (index >= tree_size)
        return;
    PatchId id = patch_id(tree_offset, num_faces, index);
    ids[index] = (int4)(id.face, id.level, id.i, id.j);
}
