/* Used patches, compact topology and push-down (ALGORITHM.md section 4), one work-item per
 * final link or per TREE node. Links are int2 (sender, receiver) global TREE indices.
 * Requires common.cl. */

/* Flags TREE node `node` and its ancestors up to its face's root: the subtrees that hold a
 * linked patch ("occupied"). A walk stops at a node already flagged: the walk that flagged it
 * goes on to the root, or to a node flagged before, so every ancestor ends flagged whichever
 * walks stop. One int written per level; all writes store 1: the races are benign.
 * occupied: int (T). */
inline void occupy(__global int *occupied, __global const int *tree_offset, int num_faces,
                   int node)
{
    int base = tree_offset[face_of(tree_offset, num_faces, node)];
    for (int t = node - base;; t = (t - 1) >> 2) {
        if (occupied[base + t])
            return;
        occupied[base + t] = 1;
        if (t == 0)
            return;
    }
}

/* Flags the subtrees that hold the sender or the receiver of a final link (occupy), into
 * cleared flags. links: int2 (count); tree_offset: int (F + 1); occupied: int (T). */
__kernel void occupy_linked(__global const int2 *links, COUNT_ARGS,
                            __global const int *tree_offset, const int num_faces,
                            __global int *occupied)
{
    const int count = COUNT_OF();
    int gid = get_global_id(0);
    if (gid >= count)
        return;
    int2 link = links[gid];
    occupy(occupied, tree_offset, num_faces, link.x);
    occupy(occupied, tree_offset, num_faces, link.y);
}

/* The marks closed upward and sideways, per TREE node without iterating: a face's root is
 * marked (a face no link names is still lit and drawn), any other node iff its own subtree or
 * a sibling's holds a linked patch. occupied: int (T), from occupy_linked; tree_offset: int
 * (F + 1); marks: char (T), every one written. */
__kernel void close_marks(__global const int *occupied, const int tree_size,
                          __global const int *tree_offset, const int num_faces,
                          __global char *marks)
{
    int node = get_global_id(0);
    if (node >= tree_size)
        return;
    int t = node - tree_offset[face_of(tree_offset, num_faces, node)];
    if (t == 0) {
        marks[node] = 1;
        return;
    }
    int first = node - (t - 1) % 4;
    marks[node] = (occupied[first] | occupied[first + 1] | occupied[first + 2]
                   | occupied[first + 3]) != 0;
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
