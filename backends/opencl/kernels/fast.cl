/* Bookkeeping of the fast path (fast_plan.py): the counts it keeps on the device between
 * launches sized from a capacity plan, the overflow flag and the status read once at the end.
 * Each kernel is a single work-item. Requires common.cl. */

/* After the scan of a refinement round: `total` (long, children << 32 | final) gives the next
 * queue's length and the final links appended. If either would overflow its capacity the flag
 * is raised and the round writes nothing (queue_count = 0), so later launches do nothing; the
 * replay is then discarded. first_final receives the final list's length before the round. */
__kernel void refine_round(__global const long *total, __global int *queue_count,
                           __global int *next_count, const int next_capacity,
                           __global int *link_count, const int link_capacity,
                           __global int *first_final, __global int *overflow,
                           __global int *rounds)
{
    long t = total[0];
    long children = t >> 32, finals = t & 0xffffffffL;
    int before = link_count[0];
    first_final[0] = before;
    if (queue_count[0] > 0)
        rounds[0] += 1;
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
