/* Float atomic add on global memory: the native cl_ext_float_atomics add where it is asked for
 * (HAVE_FLOAT_ATOMIC_ADD, built as OpenCL C 3.0) and the compiler reports global fp32 add; on
 * NVIDIA's platform (HAVE_NV_FLOAT_ATOMIC_ADD) the PTX reduction red.global.add.f32 inline,
 * which NVIDIA's OpenCL compiler accepts (generic addressing of a __global pointer: the
 * address is the pointer's value); else a compare-and-swap loop on the float's bits (OpenCL
 * 1.1 core 32-bit atomics). The kernel float_atomic_add_is_native tells the host which one was
 * built. */

#if defined(HAVE_FLOAT_ATOMIC_ADD) && defined(__opencl_c_ext_fp32_global_atomic_add)
#define NATIVE_FLOAT_ATOMIC_ADD 1
inline void atomic_add_float(volatile __global float *address, float value)
{
    atomic_fetch_add_explicit((volatile __global atomic_float *)address, value,
                              memory_order_relaxed, memory_scope_device);
}
#elif defined(HAVE_NV_FLOAT_ATOMIC_ADD)
#define NATIVE_FLOAT_ATOMIC_ADD 1
inline void atomic_add_float(volatile __global float *address, float value)
{
    asm volatile("red.global.add.f32 [%0], %1;" :: "l"(address), "f"(value) : "memory");
}
#else
#define NATIVE_FLOAT_ATOMIC_ADD 0
inline void atomic_add_float(volatile __global float *address, float value)
{
    volatile __global uint *bits = (volatile __global uint *)address;
    uint seen = *bits;
    uint expected;
    do {
        expected = seen;
        seen = atomic_cmpxchg(bits, expected, as_uint(as_float(expected) + value));
    } while (seen != expected);
}
#endif

/* Scatter-add: out[index[i]] += value[i] for every i < count (any order; float sums).
 * index: int (count); value: float (count); out: float (any length covering index). */
__kernel void scatter_add(__global const int *index, __global const float *value,
                          const int count, __global float *out)
{
    int gid = get_global_id(0);
    if (gid >= count)
        return;
    atomic_add_float(out + index[gid], value[gid]);
}

/* native: int (1), 1 when atomic_add_float is the native add, 0 for the compare-and-swap loop. */
__kernel void float_atomic_add_is_native(__global int *native)
{
    native[0] = NATIVE_FLOAT_ATOMIC_ADD;
}
