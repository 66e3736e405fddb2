/* Shared definitions of the linkbench OpenCL kernels (OpenCL C 1.2, float32): the scene
 * arguments, the oracle and link-kind codes, vector helpers and TREE index arithmetic. Every
 * program starts with this file (kernels/programs.py).
 *
 * Scene buffers, passed to every kernel as SCENE_ARGS:
 *   faces        float4 (F * FACE_STRIDE), per face: (origin, area), (u, 0), (v, 0), (n, 0),
 *                (t, 0), (b, 0), (box_min, 0), (box_max, 0) with the local frame
 *                t = normalize(u), b = n x t and the face's axis-aligned bounding box.
 *   tree_offset  int (F + 1), first global TREE index of each face; tree_offset[F] = TREE size.
 *   face_levels  int (F), deepest level L_f of each face.
 *   node_ids     int4 (T), (face, level, i, j) of every TREE node (kernel node_ids).
 *   num_faces    F.
 *
 * Products are not contracted into fused multiply-adds, so every device rounds the same way,
 * and dot products are summed as in the float64 reference (dot3).
 */
#pragma OPENCL FP_CONTRACT OFF

#define FACE_STRIDE 8
/* Rows of a face record holding its axis-aligned bounding box. */
#define FACE_BOX_MIN 6
#define FACE_BOX_MAX 7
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

/* Element counts of the link kernels: the host's value `count_host`, or, where the pointer
 * `count_at` is not NULL, the value the device holds there. The staged stages pass the host
 * count and NULL; the fast path launches at its planned capacity and passes the count it keeps
 * on the device, so no count is read to the host. */
#define COUNT_ARGS const int count_host, __global const int *count_at
#define COUNT_OF() (count_at ? count_at[0] : count_host)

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
