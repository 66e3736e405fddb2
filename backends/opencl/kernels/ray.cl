/* Ray against parallelogram, shared by the shadow rays of the direct light (light.cl) and the
 * camera rays of the render (render.cl). Requires common.cl. */

/* Ray start + t d against the parallelogram origin + a u + b v (t, a, b; t = +inf when the ray
 * is parallel to its plane). Returns the plane normal u x v's dot with d in *facing. */
inline float3 ray_parallelogram(float3 start, float3 d, float3 origin, float3 u, float3 v,
                                float *facing)
{
    float3 normal = cross3(u, v);
    float norm2 = dot3(normal, normal);
    float denom = dot3(d, normal);
    *facing = denom;
    float t = denom != 0.0f ? dot3(origin - start, normal) / denom : INFINITY;
    float3 rel = start + (isfinite(t) ? t : 0.0f) * d - origin;
    float a = dot3(cross3(rel, v), normal) / norm2;
    float b = dot3(cross3(u, rel), normal) / norm2;
    return (float3)(t, a, b);
}

inline int in_unit_square(float3 tab)
{
    return tab.y >= 0.0f && tab.y <= 1.0f && tab.z >= 0.0f && tab.z <= 1.0f;
}
