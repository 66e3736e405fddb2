/* Used patches, compact topology and push-down (ALGORITHM.md section 4), one work-item per
 * final link or per TREE node. Links are int2 (sender, receiver) global TREE indices.
 * Requires common.cl. */

/* Marks TREE node `node` and closes its marks upward and sideways: its 3 siblings and its
 * parent, then theirs, up to its face's root. A walk stops at a parent that is already marked:
 * whoever marked it (a link's walk through it or through one of its children, or a walk that
 * marked it as a sibling from its parent's level) closes every level above it, so the marks
 * end closed whichever walks stop. All writes store 1: the races are benign. marks: char (T). */
inline void mark_closed(__global char *marks, __global const int *tree_offset, int num_faces,
                        int node)
{
    int base = tree_offset[face_of(tree_offset, num_faces, node)];
    marks[node] = 1;
    for (int t = node - base; t > 0;) {
        int parent = (t - 1) >> 2;
        for (int q = 0; q < 4; ++q)
            marks[base + 4 * parent + 1 + q] = 1;
        if (marks[base + parent])
            return;
        marks[base + parent] = 1;
        t = parent;
    }
}

/* Marks the sender and receiver of every final link, each closed upward and sideways
 * (mark_closed): one launch for what was one launch and one per level. links: int2 (count);
 * tree_offset: int (F + 1); marks: char (T). */
__kernel void mark_linked(__global const int2 *links, COUNT_ARGS,
                          __global const int *tree_offset, const int num_faces,
                          __global char *marks)
{
    const int count = COUNT_OF();
    int gid = get_global_id(0);
    if (gid >= count)
        return;
    int2 link = links[gid];
    mark_closed(marks, tree_offset, num_faces, link.x);
    mark_closed(marks, tree_offset, num_faces, link.y);
}

/* Clears the marks of every TREE node but the faces' roots, which it marks (a face no link
 * names is still lit and drawn): one launch before mark_linked. tree_offset: int (F + 1);
 * marks: char (T). */
__kernel void clear_marks(__global char *marks, const int tree_size,
                          __global const int *tree_offset, const int num_faces)
{
    int node = get_global_id(0);
    if (node < tree_size)
        marks[node] = tree_offset[face_of(tree_offset, num_faces, node)] == node;
}

/* Compact topology per TREE node. marks: char (T); offsets: int (T + 1), exclusive scan of the
 * marks; compact: int (T), compact index or -1; key, level, parent, first_child: int (NP). */
__kernel void topology(__global const char *marks, __global const int *offsets,
                       const int tree_size, __global const int *tree_offset,
                       __global const int *face_levels, const int num_faces,
                       __global int *compact, __global int *key, __global int *level,
                       __global int *parent, __global int *first_child)
{
    int node = get_global_id(0);
    if (node >= tree_size)
        return;
    if (!marks[node]) {
        compact[node] = -1;
        return;
    }
    int index = offsets[node];
    int face = face_of(tree_offset, num_faces, node);
    int base = tree_offset[face];
    int t = node - base;
    int l = level_of(t);
    compact[node] = index;
    key[index] = node;
    level[index] = l;
    parent[index] = t > 0 ? offsets[base + ((t - 1) >> 2)] : -1;
    int child0 = base + 4 * t + 1;
    first_child[index] = (l < face_levels[face] && marks[child0]) ? offsets[child0] : -1;
}

/* Push-down, count: 4 for a link whose receiver has children in the compact tree, else 1.
 * links: int2 (count); compact: int (T); first_child: int (NP); counts: int (count). */
__kernel void push_count(__global const int2 *links, COUNT_ARGS,
                         __global const int *compact, __global const int *first_child,
                         __global int *counts)
{
    const int count = COUNT_OF();
    int gid = get_global_id(0);
    if (gid >= count)
        return;
    counts[gid] = first_child[compact[links[gid].y]] >= 0 ? 4 : 1;
}

/* Push-down, write: the link itself, or 4 links to the receiver's children (same sender).
 * offsets: int (count + 1) exclusive scan of push_count; key: int (NP); out: int2. */
__kernel void push_write(__global const int2 *links, COUNT_ARGS,
                         __global const int *compact, __global const int *first_child,
                         __global const int *key, __global const int *offsets,
                         __global int2 *out)
{
    const int count = COUNT_OF();
    int gid = get_global_id(0);
    if (gid >= count)
        return;
    int2 link = links[gid];
    int first = first_child[compact[link.y]];
    int at = offsets[gid];
    if (first < 0) {
        out[at] = link;
        return;
    }
    for (int q = 0; q < 4; ++q)
        out[at + q] = (int2)(link.x, key[first + q]);
}
