/* Exclusive scan in three kernels: per-chunk partial sums, one work-group scanning the partials,
 * and the chunk-wise write. Each work-item handles one contiguous chunk serially, which suits CPU
 * devices and keeps the GPU's partial scan small.
 *
 * A variant is chosen at build time:
 *   SCAN_DECISION: char oracle decisions -> long (children << 32 | final), see common.cl codes;
 *   SCAN_FLAG:     char 0/1 flags -> int;
 *   SCAN_COUNT:    int counts -> int.
 * Output: SCAN_OUT_T (n + 1), out[i] = sum of the first i values, out[n] = total.
 * n is the host's n_host, or where n_at is not NULL the device's value there (fast paths: the
 * launch is sized for a capacity, the length is kept on the device). */

#define N_ARGS const int n_host, __global const int *n_at
#define N_OF() (n_at ? n_at[0] : n_host)

#if defined(SCAN_DECISION)
#define SCAN_IN_T char
#define SCAN_OUT_T long
#define SCAN_VALUE(x) ((x) == 1 ? 1L : (x) == 4 ? (16L << 32) : (x) >= 2 ? (4L << 32) : 0L)
#elif defined(SCAN_FLAG)
#define SCAN_IN_T char
#define SCAN_OUT_T int
#define SCAN_VALUE(x) ((int)(x))
#elif defined(SCAN_COUNT)
#define SCAN_IN_T int
#define SCAN_OUT_T int
#define SCAN_VALUE(x) (x)
#else
#error "define one of SCAN_DECISION, SCAN_FLAG, SCAN_COUNT"
#endif

/* partial: SCAN_OUT_T (num_chunks), the sum of each chunk of `chunk` values. */
__kernel void scan_partials(__global const SCAN_IN_T *in, N_ARGS, const int chunk,
                            __global SCAN_OUT_T *partial)
{
    const int n = N_OF();
    int g = get_global_id(0);
    int begin = g * chunk;
    if (begin >= n)     /* past the last chunk (the launch is rounded up) */
        return;
    int end = min(begin + chunk, n);
    SCAN_OUT_T sum = 0;
    for (int i = begin; i < end; ++i)
        sum += SCAN_VALUE(in[i]);
    partial[g] = sum;
}

/* One work-group: partial becomes its exclusive scan; out[n] gets the total, and so does
 * total_at[0] where total_at is not NULL. num_chunks: the chunks launched (chunks past n hold
 * no partial and are not read). scratch: local SCAN_OUT_T (local size). */
__kernel void scan_partials_exclusive(__global SCAN_OUT_T *partial, const int chunks_launched,
                                      const int chunk, __global SCAN_OUT_T *out, N_ARGS,
                                      __global SCAN_OUT_T *total_at,
                                      __local SCAN_OUT_T *scratch)
{
    const int n = N_OF();
    const int num_chunks = min(chunks_launched, (n + chunk - 1) / chunk);
    int lid = get_local_id(0);
    int size = get_local_size(0);
    int per = (num_chunks + size - 1) / size;
    int begin = min(lid * per, num_chunks);
    int end = min(begin + per, num_chunks);
    SCAN_OUT_T sum = 0;
    for (int i = begin; i < end; ++i)
        sum += partial[i];
    scratch[lid] = sum;
    barrier(CLK_LOCAL_MEM_FENCE);
    for (int offset = 1; offset < size; offset <<= 1) {
        SCAN_OUT_T left = lid >= offset ? scratch[lid - offset] : 0;
        barrier(CLK_LOCAL_MEM_FENCE);
        scratch[lid] += left;
        barrier(CLK_LOCAL_MEM_FENCE);
    }
    SCAN_OUT_T run = scratch[lid] - sum;
    for (int i = begin; i < end; ++i) {
        SCAN_OUT_T value = partial[i];
        partial[i] = run;
        run += value;
    }
    if (lid == size - 1) {
        out[n] = scratch[size - 1];
        if (total_at)
            total_at[0] = scratch[size - 1];
    }
}

/* out[i] for the chunk of work-item g, starting from the chunk's exclusive partial. */
__kernel void scan_write(__global const SCAN_IN_T *in, N_ARGS, const int chunk,
                         __global const SCAN_OUT_T *partial, __global SCAN_OUT_T *out)
{
    const int n = N_OF();
    int g = get_global_id(0);
    int begin = g * chunk;
    if (begin >= n)
        return;
    int end = min(begin + chunk, n);
    SCAN_OUT_T run = partial[g];
    for (int i = begin; i < end; ++i) {
        out[i] = run;
        run += SCAN_VALUE(in[i]);
    }
}
