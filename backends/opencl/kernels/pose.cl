/* Device posing of a moving scene's faces and lights (framework.dynamic.rigid, scene_pose.py).
 *
 * Each face or light of a moving group maps as pivot + translation + R (x - pivot) (origin)
 * and R x (edges); its record then follows as the host's framework.core.geometry builds it and
 * patch.py lays it out. Every value is the host's float64 operation in the host's order, and
 * nothing is contracted into a fused multiply-add (FP_CONTRACT OFF here and in common.cl; the
 * program is built without -cl-mad-enable or fast-math, programs.EXACT_PROGRAMS), so each
 * record equals the host upload's bit for bit, rounded to float32 once where the table is
 * float32. Needs cl_khr_fp64: without it the program holds no kernels.
 *
 * Buffers:
 *   rest         double4 (N * REST_ROWS): origin, u, v (w = 0) of each rest face or light.
 *   group        int (N): the moving group of each face or light, -1 at rest.
 *   poses        double (G * POSE_STRIDE): per group R row-major (9), pivot (3), translation (3).
 *   faces        float4 (F * FACE_STRIDE), faces64 double4 (F * FACE64_ROWS), materials float4
 *                (F * 2), lights float4 (L * LIGHT_ROWS): the records of patch.py.
 */
#pragma OPENCL FP_CONTRACT OFF

#ifdef cl_khr_fp64
#pragma OPENCL EXTENSION cl_khr_fp64 : enable

#define REST_ROWS 3
#define POSE_STRIDE 15
#define POSE_PIVOT 9
#define POSE_TRANSLATION 12
#define FACE64_ROWS 6
#define MATERIAL_ROWS 2
#define LIGHT_ROWS 4

/* R x as rigid.rotate: row i is (R[i, 0] x0 + R[i, 1] x1) + R[i, 2] x2. */
inline double3 pose_rotate(__global const double *r, double3 x)
{
    return (double3)((r[0] * x.x + r[1] * x.y) + r[2] * x.z,
                     (r[3] * x.x + r[4] * x.y) + r[5] * x.z,
                     (r[6] * x.x + r[7] * x.y) + r[8] * x.z);
}

inline double3 pose_row(__global const double *p)
{
    return (double3)(p[0], p[1], p[2]);
}

/* Pose.point: (pivot + translation) + R (x - pivot). */
inline double3 pose_point(__global const double *pose, double3 x)
{
    double3 pivot = pose_row(pose + POSE_PIVOT);
    return (pivot + pose_row(pose + POSE_TRANSLATION)) + pose_rotate(pose, x - pivot);
}

/* np.cross of two 3-vectors, in its order. */
inline double3 cross_d(double3 a, double3 b)
{
    return (double3)(a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x);
}

/* np.linalg.norm of a 3-vector: sqrt((x0^2 + x1^2) + x2^2), correctly rounded. */
inline double length_d(double3 x)
{
    return sqrt((x.x * x.x + x.y * x.y) + x.z * x.z);
}

/* One step of NumPy's minimum / maximum reduction over the corners: the running value where
 * it is strictly smaller (larger), else the next corner (so of +0 and -0 the later wins). */
inline double3 min_step(double3 m, double3 c)
{
    return (double3)(m.x < c.x ? m.x : c.x, m.y < c.y ? m.y : c.y, m.z < c.z ? m.z : c.z);
}

inline double3 max_step(double3 m, double3 c)
{
    return (double3)(m.x > c.x ? m.x : c.x, m.y > c.y ? m.y : c.y, m.z > c.z ? m.z : c.z);
}

/* Origin, u and v of rest item `index` posed by its group's pose (group -1: at rest). */
inline void pose_item(__global const double4 *rest, __global const int *group,
                      __global const double *poses, int index, double3 *o, double3 *u,
                      double3 *v)
{
    __global const double4 *item = rest + REST_ROWS * index;
    *o = item[0].xyz;
    *u = item[1].xyz;
    *v = item[2].xyz;
    int g = group[index];
    if (g >= 0) {
        __global const double *pose = poses + POSE_STRIDE * g;
        *o = pose_point(pose, *o);
        *u = pose_rotate(pose, *u);
        *v = pose_rotate(pose, *v);
    }
}

inline float4 row_f(double3 x, double w)
{
    return (float4)(convert_float3(x), (float)w);
}

/* Face f posed, then its records as geometry.face_arrays and patch.face_table make them:
 * normal = (u x v) / |u x v|, tangent = u / |u|, bitangent = normal x tangent, area
 * |u x v|, the box of the corners o, o + u, o + v, (o + u) + v in that order. faces64 is
 * written where write64 (the runtime searches bins in double); materials are copied. */
__kernel void pose_faces(__global const double4 *rest, __global const int *group,
                         __global const double *poses, __global const float4 *rest_materials,
                         const int num_faces, __global float4 *faces,
                         __global double4 *faces64, const int write64,
                         __global float4 *materials)
{
    int f = get_global_id(0);
    if (f >= num_faces)
        return;
    double3 o, u, v;
    pose_item(rest, group, poses, f, &o, &u, &v);
    double3 c = cross_d(u, v);
    double area = length_d(c);
    double3 normal = c / area;
    double3 tangent = u / length_d(u);
    double3 bitangent = cross_d(normal, tangent);
    double3 ou = o + u, ov = o + v, ouv = ou + v;
    double3 low = min_step(min_step(min_step(o, ou), ov), ouv);
    double3 high = max_step(max_step(max_step(o, ou), ov), ouv);
    __global float4 *record = faces + FACE_STRIDE * f;
    record[0] = row_f(o, area);
    record[1] = row_f(u, 0.0);
    record[2] = row_f(v, 0.0);
    record[3] = row_f(normal, 0.0);
    record[4] = row_f(tangent, 0.0);
    record[5] = row_f(bitangent, 0.0);
    record[FACE_BOX_MIN] = row_f(low, 0.0);
    record[FACE_BOX_MAX] = row_f(high, 0.0);
    if (write64) {
        __global double4 *record64 = faces64 + FACE64_ROWS * f;
        record64[0] = (double4)(o, 0.0);
        record64[1] = (double4)(u, 0.0);
        record64[2] = (double4)(v, 0.0);
        record64[3] = (double4)(normal, 0.0);
        record64[4] = (double4)(tangent, 0.0);
        record64[5] = (double4)(bitangent, 0.0);
    }
    materials[MATERIAL_ROWS * f] = rest_materials[MATERIAL_ROWS * f];
    materials[MATERIAL_ROWS * f + 1] = rest_materials[MATERIAL_ROWS * f + 1];
}

/* Light l posed as a face is, then its record as geometry.light_arrays and patch.light_table
 * make it: (origin, |u x v|), (u, 0), (v, 0), (radiance, 0), the radiance row copied. */
__kernel void pose_lights(__global const double4 *rest, __global const int *group,
                          __global const double *poses, __global const float4 *radiance,
                          const int num_lights, __global float4 *lights)
{
    int l = get_global_id(0);
    if (l >= num_lights)
        return;
    double3 o, u, v;
    pose_item(rest, group, poses, l, &o, &u, &v);
    __global float4 *record = lights + LIGHT_ROWS * l;
    record[0] = row_f(o, length_d(cross_d(u, v)));
    record[1] = row_f(u, 0.0);
    record[2] = row_f(v, 0.0);
    record[3] = radiance[l];
}
#endif
