/* Patch geometry the kernels share (ALGORITHM.md sections 2-3): the (face, level, i, j) of a
 * TREE index, a patch's corners, centre, frame and area, and the front bin of a direction.
 * Requires common.cl. */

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

/* Largest coordinate magnitude of the faces fs and fr (their bounding boxes): the scale of the
 * float32 rounding of points on a link between them, whatever lies elsewhere in the scene. */
inline float pair_scale(__global const float4 *faces, int fs, int fr)
{
    __global const float4 *a = faces + FACE_STRIDE * fs;
    __global const float4 *b = faces + FACE_STRIDE * fr;
    float3 m = fmax(fmax(fabs(a[FACE_BOX_MIN].xyz), fabs(a[FACE_BOX_MAX].xyz)),
                    fmax(fabs(b[FACE_BOX_MIN].xyz), fabs(b[FACE_BOX_MAX].xyz)));
    return fmax(fmax(m.x, m.y), m.z);
}

/* Rounding bound of the frame coordinates of the direction between two patch centres at
 * distance dist whose coordinates are at most `scale` in magnitude: the centres' float32
 * rounding, divided by the distance, plus that of the frame. */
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
