/* leafrows.c - the leaves' triangles laid out in rows, the layout the traversal reads.
 *
 * The .kdtree format (and a fresh build) gives each leaf a run of triangle indices in leaf_refs
 * and each triangle one 48-byte record in tris. Reading a leaf that way is a chain of dependent
 * loads (node, then its index run, then up to four records in four places) and two 4 x 4
 * transposes per four triangles. The rows keep, for each leaf of n triangles starting at
 * leaf_refs entry f, the block at float offset 10 f:
 *
 *     ax[0..n) ay[0..n) az[0..n) bx[0..n) by[0..n) bz[0..n) cx[0..n) cy[0..n) cz[0..n) id[0..n)
 *
 * the nine vertex coordinates of the watertight record (triangle.h), each over the leaf's
 * triangles in leaf order, then the triangle indices (uint32). Four triangles i..i+3 of a leaf
 * are then nine unaligned 16-byte loads at ax + i, ay + i, ... with no transpose, from one
 * contiguous block of 40 n bytes. Lanes past the leaf's end read the next row or the next leaf
 * (the array ends with 4 floats of padding) and are masked off.
 *
 * Measured before adopting it (scratch driver over kdrt_tree_intersect, dragon-1600k, 512^2
 * primary rays, one thread, interleaved runs, best of 7): 2.79 -> 3.17 Mrays/s with the same
 * hits bit for bit; callgrind counts about as many instructions (34.2M -> 34.0M for 128^2 rays),
 * so the gain is the shorter chain of cache misses, not arithmetic.
 *
 * Memory: 40 bytes per leaf reference. A built tree then drops its triangle records (48 bytes per
 * triangle: the scene's vertices again) and its leaf lists (the rows' last rows), and recomputes
 * both when it is saved; a loaded tree keeps them in its file mapping.
 *
 * The block of a leaf sits at 10 f, so the leaves' lists must not overlap. The builder's never
 * do (they tile leaf_refs); the format allows lists that share entries, and for such a file the
 * tree gets its own copy of the nodes with the lists renumbered one after the other (then its
 * leaf lists are the rows', as for a built tree). */
#include "kdtree/kdtree.h"

#include <stdlib.h>
#include <string.h>

/* 1 when the leaves' lists are pairwise disjoint; -1 when out of memory. */
static int lists_disjoint(const kdrt_tree *tree)
{
    uint8_t *used = calloc((size_t)tree->leaf_ref_count + 1, 1);
    if (!used) return -1;
    int ok = 1;
    for (uint32_t i = 0; i < tree->node_count && ok; i++) {
        const kdrt__node *nd = &tree->nodes[i];
        if (!kdrt__node_is_leaf(nd)) continue;
        const uint32_t first = kdrt__node_index(nd), count = nd->word.prim_count;
        for (uint32_t j = 0; j < count && ok; j++) {
            ok = !used[first + j];
            used[first + j] = 1;
        }
    }
    free(used);
    return ok;
}

/* Give the tree its own nodes whose leaf lists follow one another in node order. */
static kdrt_status renumber_lists(kdrt_tree *tree, kdrt__node **nodes_out, uint64_t *total_out)
{
    uint64_t total = 0;
    for (uint32_t i = 0; i < tree->node_count; i++)
        if (kdrt__node_is_leaf(&tree->nodes[i])) total += tree->nodes[i].word.prim_count;
    if (total > KDRT__NODE_MAX_INDEX)
        return kdrt__fail(KDRT_ERR_LIMIT, "kd-tree: the leaves' lists share entries and hold %llu references "
                          "once separated (limit 2^30)", (unsigned long long)total);
    kdrt__node *nodes = kdrt__aligned_alloc((size_t)tree->node_count * sizeof *nodes);
    if (!nodes) return kdrt__fail(KDRT_ERR_OUT_OF_MEMORY, "kd-tree: out of memory for a copy of the nodes");
    uint32_t next = 0;
    for (uint32_t i = 0; i < tree->node_count; i++) {
        nodes[i] = tree->nodes[i];
        if (!kdrt__node_is_leaf(&nodes[i])) continue;
        nodes[i] = kdrt__make_leaf(next, nodes[i].word.prim_count);
        next += nodes[i].word.prim_count;
    }
    *nodes_out = nodes;
    *total_out = total;
    return KDRT_OK;
}

kdrt_status kdrt__leaf_rows_build(kdrt_tree *tree, const kdrt__tri *tris, bool check_lists)
{
    /* the leaves read their lists from the old nodes, the rows go where the new ones say */
    const kdrt__node *old_nodes = tree->nodes, *new_nodes = tree->nodes;
    kdrt__node *copy = NULL;
    uint64_t entries = tree->leaf_ref_count;
    if (check_lists) {
        const int disjoint = lists_disjoint(tree);
        if (disjoint < 0) return kdrt__fail(KDRT_ERR_OUT_OF_MEMORY, "kd-tree: out of memory checking the leaf lists");
        if (!disjoint) {
            const kdrt_status st = renumber_lists(tree, &copy, &entries);
            if (st != KDRT_OK) return st;
            new_nodes = copy;
        }
    }
    const size_t n = (size_t)entries * KDRT__ROW_FLOATS + KDRT__ROW_PADDING;
    float *rows = kdrt__aligned_alloc(n * sizeof *rows);
    if (!rows) {
        kdrt__aligned_free(copy);
        return kdrt__fail(KDRT_ERR_OUT_OF_MEMORY, "kd-tree: out of memory for the leaf rows (%zu bytes)",
                          n * sizeof *rows);
    }
    memset(rows + n - KDRT__ROW_PADDING, 0, KDRT__ROW_PADDING * sizeof *rows);
    const uint32_t *refs = tree->leaf_refs;
    const long node_count = (long)tree->node_count;
#ifdef _OPENMP
#  pragma omp parallel for schedule(static, 4096) default(none) shared(rows, old_nodes, new_nodes, refs, tris, node_count)
#endif
    for (long i = 0; i < node_count; i++) {
        const kdrt__node *nd = &old_nodes[i];
        if (!kdrt__node_is_leaf(nd)) continue;
        const uint32_t first = kdrt__node_index(nd), count = nd->word.prim_count;
        float *b = rows + (size_t)KDRT__ROW_FLOATS * kdrt__node_index(&new_nodes[i]);
        for (uint32_t j = 0; j < count; j++) {
            const uint32_t id = refs[first + j];
            for (uint32_t r = 0; r < 9; r++) b[r * count + j] = tris[id].data[r];
            memcpy(&b[9 * count + j], &id, sizeof id);
        }
    }
    tree->leaf_rows = rows;
    if (copy) {
        tree->nodes = copy;
        tree->nodes_owned = copy;
        tree->leaf_refs = NULL;   /* the rows' lists, which the nodes now index */
        tree->leaf_ref_count = (uint32_t)entries;
    }
    return KDRT_OK;
}

kdrt_status kdrt__tree_tris(const kdrt_tree *tree, const kdrt__tri **tris, kdrt__tri **owned)
{
    *owned = NULL;
    *tris = tree->tris;
    if (tree->tris) return KDRT_OK;
    const kdrt_status st = kdrt__tris_build(tree->scene, owned);
    *tris = *owned;
    return st;
}

kdrt_status kdrt__tree_refs(const kdrt_tree *tree, const uint32_t **refs, uint32_t **owned)
{
    *owned = NULL;
    *refs = tree->leaf_refs;
    if (tree->leaf_refs) return KDRT_OK;
    uint32_t *r = kdrt__aligned_alloc(((size_t)tree->leaf_ref_count + 1) * sizeof *r);
    if (!r) return kdrt__fail(KDRT_ERR_OUT_OF_MEMORY, "kd-tree: out of memory for the leaf lists");
    for (uint32_t i = 0; i < tree->node_count; i++) {
        const kdrt__node *nd = &tree->nodes[i];
        if (kdrt__node_is_leaf(nd) && nd->word.prim_count)
            memcpy(r + kdrt__node_index(nd), kdrt__leaf_ids(tree, nd), nd->word.prim_count * sizeof *r);
    }
    *owned = r;
    *refs = r;
    return KDRT_OK;
}
