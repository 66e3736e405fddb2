/* Exclusive scan in two flavours (kernels/scan.py picks one per device kind):
 *
 * - chunks (CPUs), three kernels: each work-item sums one contiguous chunk serially
 *   (scan_partials), one work-group scans the chunk sums (scan_partials_exclusive), and each
 *   work-item writes its chunk serially (scan_write). Few long serial loops suit a CPU's few
 *   threads.
 * - tiled (GPUs), two kernels: each work-group reduces a tile of local size x items consecutive
 *   values with coalesced loads, and the last work-group to finish its tile scans the tile sums
 *   (scan_tile_sums); then each work-group scans its tile slice by slice in local memory
 *   (scan_tile_write).
 *
 * A variant is chosen at build time:
 *   SCAN_DECISION: char oracle decisions -> long (children << 32 | final), see common.cl codes;
 *   SCAN_FLAG:     char 0/1 flags -> int;
 *   SCAN_COUNT:    int counts -> int.
 * Output: SCAN_OUT_T (n + 1), out[i] = sum of the first i values, out[n] = total; nothing past
 * out[n] is written.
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

/* One work-group: partial[0, num_chunks) becomes its exclusive scan; out[n] gets the total,
 * and so does total_at[0] where total_at is not NULL. The partials are read and written through
 * a volatile pointer: in scan_tile_sums other work-groups wrote them in the same launch.
 * scratch: local SCAN_OUT_T (local size). */
inline void scan_partials_in_group(volatile __global SCAN_OUT_T *partial, const int num_chunks,
                                   __global SCAN_OUT_T *out, const int n,
                                   __global SCAN_OUT_T *total_at, __local SCAN_OUT_T *scratch)
{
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

/* The chunks flavour's middle kernel, one work-group: scan_partials_in_group over the chunks
 * that hold values. chunks_launched: the chunks launched; those past n hold no partial and are
 * not read. chunk: values per chunk. scratch: local SCAN_OUT_T (local size). */
__kernel void scan_partials_exclusive(__global SCAN_OUT_T *partial, const int chunks_launched,
                                      const int chunk, __global SCAN_OUT_T *out, N_ARGS,
                                      __global SCAN_OUT_T *total_at,
                                      __local SCAN_OUT_T *scratch)
{
    const int n = N_OF();
    scan_partials_in_group(partial, min(chunks_launched, (n + chunk - 1) / chunk), out, n,
                           total_at, scratch);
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

/* ----- tiled flavour ------------------------------------------------------------------------
 * Work-group g of L work-items (a power of two) owns the tile of L * items values from
 * g * L * items; work-item i reads tile_base + i + j * L for j < items, so neighbouring
 * work-items read neighbouring values. A tile at or past n returns at once (the whole group:
 * its start is uniform), so no work-item skips a barrier that another reaches. */

/* partial[g]: the sum of tile g, by a tree reduction in local memory. The last work-group to
 * add its tile's sum (the ticket: an atomic count of the tiles done, int (1), 0 between
 * launches) then scans the partials in place (scan_partials_in_group, out[n] and total_at as
 * there) and sets the ticket back to 0. Its reads see every partial: each was written, and
 * fenced, before its group took a ticket. With n = 0 work-group 0 counts as the one tile
 * (partial 0, total 0). scratch: local SCAN_OUT_T (L). */
__kernel void scan_tile_sums(__global const SCAN_IN_T *in, N_ARGS, const int items,
                             volatile __global SCAN_OUT_T *partial, __global SCAN_OUT_T *out,
                             __global SCAN_OUT_T *total_at, volatile __global int *ticket,
                             __local SCAN_OUT_T *scratch)
{
    __local int last;
    const int n = N_OF();
    const int size = get_local_size(0), lid = get_local_id(0), group = get_group_id(0);
    const int base = group * size * items;
    const int tiles = max(1, (n + size * items - 1) / (size * items));
    if (group >= tiles)
        return;
    SCAN_OUT_T sum = 0;
    for (int j = 0, i = base + lid; j < items && i < n; ++j, i += size)
        sum += SCAN_VALUE(in[i]);
    scratch[lid] = sum;
    barrier(CLK_LOCAL_MEM_FENCE);
    for (int stride = size >> 1; stride > 0; stride >>= 1) {
        if (lid < stride)
            scratch[lid] += scratch[lid + stride];
        barrier(CLK_LOCAL_MEM_FENCE);
    }
    if (lid == 0) {
        partial[group] = scratch[0];
        mem_fence(CLK_GLOBAL_MEM_FENCE);
        last = atomic_inc(ticket) == tiles - 1;
    }
    barrier(CLK_LOCAL_MEM_FENCE | CLK_GLOBAL_MEM_FENCE);
    if (!last)
        return;
    mem_fence(CLK_GLOBAL_MEM_FENCE);
    scan_partials_in_group(partial, tiles, out, n, total_at, scratch);
    if (lid == 0)
        *ticket = 0;
}

/* out[i] for tile g: each slice of L values is scanned in local memory (Hillis-Steele,
 * ping-pong between two halves of scratch: one barrier a step) and offset by the carry, which
 * starts at the tile's exclusive partial and grows by each slice's total.
 * scratch: local SCAN_OUT_T (2 L). */
__kernel void scan_tile_write(__global const SCAN_IN_T *in, N_ARGS, const int items,
                              __global const SCAN_OUT_T *partial, __global SCAN_OUT_T *out,
                              __local SCAN_OUT_T *scratch)
{
    const int n = N_OF();
    const int size = get_local_size(0), lid = get_local_id(0);
    const int base = get_group_id(0) * size * items;
    if (base >= n)
        return;
    const int end = min(base + size * items, n);
    SCAN_OUT_T carry = partial[get_group_id(0)];
    for (int slice = base; slice < end; slice += size) {
        const int i = slice + lid;
        const SCAN_OUT_T value = i < n ? SCAN_VALUE(in[i]) : 0;
        int from = 0;
        scratch[lid] = value;
        barrier(CLK_LOCAL_MEM_FENCE);
        for (int offset = 1; offset < size; offset <<= 1) {
            const int to = size - from;
            scratch[to + lid] = scratch[from + lid]
                                + (lid >= offset ? scratch[from + lid - offset] : 0);
            from = to;
            barrier(CLK_LOCAL_MEM_FENCE);
        }
        if (i < n)
            out[i] = carry + scratch[from + lid] - value;
        carry += scratch[from + size - 1];
        barrier(CLK_LOCAL_MEM_FENCE);   /* every carry is read before the next slice writes */
    }
}
