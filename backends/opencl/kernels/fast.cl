/* Bookkeeping of the fast path (fast_plan.py): the counts it keeps on the device between
 * launches sized from a capacity plan, the overflow flag and the status read once at the end.
 * Each kernel is a single work-item. Requires common.cl. */

/* After the scan of a refinement round: `total` (long, children << 32 | final) gives the next
 * queue's length and the final links appended. If either would overflow its capacity the flag
 * is raised and the round writes nothing (queue_count = 0), so later launches do nothing; the
 * replay is then discarded. first_final receives the final list's length before the round;
 * rounds, the rounds with a non-empty queue, the most of any root chunk (this is round `index`
 * of its chunk). */
__kernel void refine_round(__global const long *total, __global int *queue_count,
                           __global int *next_count, const int next_capacity,
                           __global int *link_count, const int link_capacity,
                           __global int *first_final, __global int *overflow,
                           __global int *rounds, const int index)
{
    long t = total[0];
    long children = t >> 32, finals = t & 0xffffffffL;
    int before = link_count[0];
    first_final[0] = before;
    if (queue_count[0] > 0 && rounds[0] < index + 1)
        rounds[0] = index + 1;
    if (children > next_capacity || before + finals > link_capacity) {
        overflow[0] = 1;
        queue_count[0] = 0;
        next_count[0] = 0;
        return;
    }
    link_count[0] = before + (int)finals;
    next_count[0] = (int)children;
}

/* A stage's output of `total` elements against its capacity: `guarded` gets the input length
 * `count` (0 on overflow, so the writing kernel writes nothing) and `out_count`, where not NULL,
 * the output length `total` (0 on overflow). */
__kernel void guard_count(__global const int *total, const int capacity,
                          __global const int *count, __global int *guarded,
                          __global int *out_count, __global int *overflow)
{
    int over = total[0] > capacity;
    if (over)
        overflow[0] = 1;
    guarded[0] = over ? 0 : count[0];
    if (out_count)
        out_count[0] = over ? 0 : total[0];
}

/* The replay's status, int (5): overflow, final links, rounds, NP, recoded links (the fields
 * of framework.flow.capacity.ReplayStatus, in order). */
__kernel void write_status(__global const int *overflow, __global const int *links,
                           __global const int *rounds, __global const int *patches,
                           __global const int *recoded, __global int *status)
{
    status[0] = overflow[0];
    status[1] = links[0];
    status[2] = rounds[0];
    status[3] = patches[0];
    status[4] = recoded[0];
}

/* ----- A planned refinement round in one pass (ROUNDS one-pass, fast_plan.py) -------------
 * Oracle, scan and refine fused: each work-group decides its links, scans its packed counts
 * (final << 16 | children; at most 16 children and 1 final a link, 256 links a group) in local
 * memory and claims its output ranges with one atomic add per word on its round's cursor, then
 * writes. The queue is read once and no per-link count reaches global memory. cursors: int
 * (2 x rounds), zero before the first round: [2q] the children round q claimed (round q + 1's
 * queue length), [2q + 1] its final links. Output order across groups is the order in which
 * groups claim; the link set is the same. */

#define ROUND_FINAL_SHIFT 16
#define ROUND_CHILD_MASK 0xffff

inline int packed_count(char code)
{
    if (code == SPLIT_BOTH)
        return 16;
    if (code == SPLIT_SENDER || code == SPLIT_RECEIVER)
        return 4;
    return code == FINAL ? 1 << ROUND_FINAL_SHIFT : 0;
}

/* The final links written by the rounds before `index`. */
inline int links_before(__global const int *cursors, int index)
{
    int links = 0;
    for (int q = 0; q < index; ++q)
        links += cursors[2 * q + 1];
    return links;
}

/* Inclusive scan of `value` over the work-group (Hillis-Steele in `scratch`, local size ints). */
inline int group_inclusive_scan(int value, __local int *scratch)
{
    int lid = get_local_id(0);
    scratch[lid] = value;
    barrier(CLK_LOCAL_MEM_FENCE);
    for (int offset = 1; offset < (int)get_local_size(0); offset <<= 1) {
        int earlier = lid >= offset ? scratch[lid - offset] : 0;
        barrier(CLK_LOCAL_MEM_FENCE);
        scratch[lid] += earlier;
        barrier(CLK_LOCAL_MEM_FENCE);
    }
    return scratch[lid];
}

/* Round `index` over queue (int2), launched over whole work-groups covering the round's
 * capacity: its length is the root links' (root_count) in round 0, else what round index - 1
 * claimed, 0 once the overflow flag is up. Children go to next_queue (queue_capacity slots),
 * final links to links (link_capacity slots) after the earlier root chunks' (link_base) and
 * the earlier rounds' ones; past either
 * capacity the flag is raised and nothing is written there. scratch: local, local size ints. */
__kernel void round_one_pass(__global const int2 *queue, __global const int *root_count,
                             __global int *cursors, const int index, SCENE_ARGS,
                             const float eps_relative, const float omega_bin,
                             const int method_iv, __global int2 *next_queue,
                             const int queue_capacity, __global int2 *links,
                             const int link_capacity, __global const int *link_base,
                             __global int *overflow, __local int *scratch)
{
    __local int base[2];
    int count = index == 0 ? root_count[0] : (overflow[0] ? 0 : cursors[2 * index - 2]);
    int gid = get_global_id(0), lid = get_local_id(0), last = get_local_size(0) - 1;
    char code = CULL;
    int2 link = (int2)(0, 0);
    if (gid < count) {
        link = queue[gid];
        code = decide(SCENE, link, eps_relative, omega_bin, method_iv);
    }
    int mine = packed_count(code);
    int inclusive = group_inclusive_scan(mine, scratch);
    if (lid == last) {
        base[0] = inclusive ? atomic_add(&cursors[2 * index], inclusive & ROUND_CHILD_MASK) : 0;
        base[1] = inclusive ? atomic_add(&cursors[2 * index + 1],
                                         inclusive >> ROUND_FINAL_SHIFT) : 0;
    }
    barrier(CLK_LOCAL_MEM_FENCE);
    if (!mine)
        return;
    int before = inclusive - mine;
    int child_at = base[0] + (before & ROUND_CHILD_MASK);
    if (code == FINAL) {
        int slot = link_base[0] + links_before(cursors, index) + base[1]
                   + (before >> ROUND_FINAL_SHIFT);
        if (slot >= link_capacity)
            overflow[0] = 1;
        else
            links[slot] = link;
    } else if (child_at + mine > queue_capacity) {
        overflow[0] = 1;
    } else {
        write_children(code, link, tree_offset, num_faces, next_queue + child_at);
    }
}

/* One work-item after the last of a root chunk's `num_rounds` one-pass rounds: its final links
 * added to the final links' length (0 after an overflow, so that later launches do nothing)
 * and the rounds whose queue had links (round 0's: the chunk's root links), the most of any
 * chunk; then the 2 * num_rounds cursors zeroed for the next chunk. */
__kernel void close_rounds(__global int *cursors, const int num_rounds,
                           __global const int *root_count, __global const int *overflow,
                           __global int *link_count, __global int *rounds)
{
    int ran = root_count[0] > 0;
    for (int q = 0; q + 1 < num_rounds; ++q)
        ran += cursors[2 * q] > 0;
    link_count[0] = overflow[0] ? 0 : link_count[0] + links_before(cursors, num_rounds);
    rounds[0] = max(rounds[0], ran);
    for (int q = 0; q < 2 * num_rounds; ++q)
        cursors[q] = 0;
}

/* One work-item at the start of a replay: overflow, rounds, final links and IV's kept links
 * zeroed, the `num_cursors` one-pass cursors zeroed and, where `roots` >= 0, root_count set to
 * it (one launch in place of a fill each). */
__kernel void start_counters(__global int *overflow, __global int *rounds,
                             __global int *link_count, __global int *kept,
                             __global int *cursors, const int num_cursors,
                             __global int *root_count, const int roots)
{
    overflow[0] = 0;
    rounds[0] = 0;
    link_count[0] = 0;
    kept[0] = 0;
    for (int q = 0; q < num_cursors; ++q)
        cursors[q] = 0;
    if (roots >= 0)
        root_count[0] = roots;
}

/* Whether the link (receiver bin `bin`, float32 distance d, compact sender s) holds its bin's
 * minimum: the 64-bit key of write_minimum_key where `alpha` is given, else the (dist bits,
 * sender) pair of write_minimum_dist / write_minimum_sender. */
inline int holds_minimum(int bin, float d, int s, __global const ulong *alpha,
                         __global const uint *alpha_dist, __global const int *alpha_sender)
{
    if (alpha)
        return alpha[bin] == (((ulong)as_uint(d) << 32) | (uint)s);
    return as_uint(d) == alpha_dist[bin] && s == alpha_sender[bin];
}

/* IV's kept links in one pass, over whole work-groups covering the links' slots: each link that
 * holds its receiver bin's minimum (holds_minimum) gets a slot of `kept` (capacity int link
 * indices) from a work-group scan of the kept flags and one atomic add a group on `total`
 * (zeroed by start_counters), so the kept list is in the order the groups claim; past the capacity the flag
 * is raised and nothing is written there (guard_count then gives the kept links 0).
 * scratch: local, local size ints. */
__kernel void keep_one_pass(__global const int *dst, __global const float *dist,
                            __global const int *sender, COUNT_ARGS,
                            __global const ulong *alpha, __global const uint *alpha_dist,
                            __global const int *alpha_sender, __global int *total,
                            const int capacity, __global int *kept, __global int *overflow,
                            __local int *scratch)
{
    __local int base;
    const int count = COUNT_OF();
    int gid = get_global_id(0), lid = get_local_id(0);
    int mine = gid < count
               && holds_minimum(dst[gid], dist[gid], sender[gid], alpha, alpha_dist, alpha_sender);
    int inclusive = group_inclusive_scan(mine, scratch);
    if (lid == (int)get_local_size(0) - 1)
        base = inclusive ? atomic_add(total, inclusive) : 0;
    barrier(CLK_LOCAL_MEM_FENCE);
    if (!mine)
        return;
    int slot = base + inclusive - 1;
    if (slot >= capacity)
        overflow[0] = 1;
    else
        kept[slot] = gid;
}
