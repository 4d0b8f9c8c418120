/* kdtree.h - the internal kD-tree: node layout, triangle data, the tree object.
 *
 * Everything is held in flat arrays indexed by 32-bit integers, never pointers, so a tree can be
 * written to a .kdtree file and memory-mapped back unchanged (spec/kdtree-format.md). */
#ifndef KDRT_KDTREE_H
#define KDRT_KDTREE_H

#include "core/core.h"
#include "scene/scene.h"

/* The 8-byte node of Wald's thesis (2004, sec. 7.3):
 *   bits[1:0]  = 0, 1, 2: inner node split on axis x, y, z;  3: leaf
 *   bits[31:2] = inner: index of the left child; the right child is at left + 1
 *                leaf:  offset of its first entry in the leaf triangle list
 *   word       = inner: split position (float);  leaf: number of triangles (uint32) */
typedef struct kdrt__node {
    union {
        float split;
        uint32_t prim_count;
    } word;
    uint32_t bits;
} kdrt__node;

#define KDRT__NODE_LEAF 3u
#define KDRT__NODE_MAX_INDEX ((1u << 30) - 1u)

static inline bool kdrt__node_is_leaf(const kdrt__node *n) { return (n->bits & 3u) == KDRT__NODE_LEAF; }
static inline uint32_t kdrt__node_axis(const kdrt__node *n) { return n->bits & 3u; }
static inline uint32_t kdrt__node_index(const kdrt__node *n) { return n->bits >> 2; }

static inline kdrt__node kdrt__make_inner(uint32_t axis, float split, uint32_t left_child)
{
    kdrt__node n;
    n.word.split = split;
    n.bits = (left_child << 2) | axis;
    return n;
}

static inline kdrt__node kdrt__make_leaf(uint32_t first_ref, uint32_t count)
{
    kdrt__node n;
    n.word.prim_count = count;
    n.bits = (first_ref << 2) | KDRT__NODE_LEAF;
    return n;
}

/* Precomputed per-triangle data for the intersection test: 48 bytes, one per scene triangle,
 * indexed by the scene-wide triangle index. Layout chosen by lib/kdtree/triangle.h. */
typedef struct kdrt__tri {
    float data[12];
} kdrt__tri;

struct kdrt_tree {
    kdrt__refcount refs;
    kdrt_scene *scene;          /* retained */

    float bounds_min[3], bounds_max[3];

    uint32_t node_count;
    const kdrt__node *nodes;    /* node 0 is the root */
    uint32_t leaf_ref_count;
    const uint32_t *leaf_refs;  /* triangle indices of all leaves, leaf after leaf, or NULL: a
                                   built tree drops them once its leaf rows (which hold them too)
                                   exist; kdrt__leaf_ids reads a leaf's from the rows */
    uint32_t triangle_count;
    const kdrt__tri *tris;      /* triangle_count records, or NULL: a built tree drops them once
                                   its leaf rows exist (kdrt__tree_tris recomputes them) */
    kdrt__node *nodes_owned;    /* a loaded tree's own copy of its nodes, or NULL (leafrows.c) */
    const float *leaf_rows;     /* the leaves' triangles in rows (lib/kdtree/leafrows.c):
                                   KDRT__ROW_FLOATS * leaf_ref_count + KDRT__ROW_PADDING floats,
                                   always owned (kdrt__aligned_free) */

    kdrt_build_options options; /* as used for the build (callbacks cleared) */
    kdrt_tree_stats stats;

    /* Storage: heap arrays (freed with kdrt__aligned_free) or a mapping released by
     * backing_release(backing). */
    void *backing;
    void (*backing_release)(void *backing);
};

/* Leaf rows: per leaf of n triangles whose leaf_refs run starts at f, at float offset
 * KDRT__ROW_FLOATS * f, nine rows of n vertex coordinates (ax ay az bx by bz cx cy cz) and one
 * row of n triangle indices (uint32). */
#define KDRT__ROW_FLOATS 10u
#define KDRT__ROW_PADDING 4u

/* Bytes of a tree's leaf rows (kdrt_tree_stats.bytes counts them). */
static inline uint64_t kdrt__leaf_rows_bytes(const kdrt_tree *tree)
{
    return tree->leaf_rows ? (uint64_t)tree->leaf_ref_count * KDRT__ROW_FLOATS * sizeof(float) : 0;
}

/* The triangle indices of a leaf node, from the leaf rows. */
static inline const uint32_t *kdrt__leaf_ids(const kdrt_tree *tree, const kdrt__node *leaf)
{
    return (const uint32_t *)(tree->leaf_rows + (size_t)KDRT__ROW_FLOATS * kdrt__node_index(leaf) +
                              9u * leaf->word.prim_count);
}

/* The leaf_refs array: tree->leaf_refs (*owned = NULL) or, when the tree dropped it, a copy
 * gathered from the leaf rows that the caller frees with kdrt__aligned_free(*owned). */
kdrt_status kdrt__tree_refs(const kdrt_tree *tree, const uint32_t **refs, uint32_t **owned);

/* Build tree->leaf_rows from the nodes, the leaf lists and the watertight records tris. With
 * check_lists (a loaded tree), leaf lists that share entries are first given their own copy of
 * the nodes (tree->nodes_owned), the leaf lists then being the rows'. */
kdrt_status kdrt__leaf_rows_build(kdrt_tree *tree, const kdrt__tri *tris, bool check_lists);

/* The tree's triangle records: tree->tris (*owned = NULL) or, when the tree dropped them, a fresh
 * copy from the scene that the caller frees with kdrt__aligned_free(*owned). */
kdrt_status kdrt__tree_tris(const kdrt_tree *tree, const kdrt__tri **tris, kdrt__tri **owned);

/* Fill tris[0..n) from the scene (the intersection test's precomputation). */
kdrt_status kdrt__tris_build(const kdrt_scene *scene, kdrt__tri **out);

/* Build the node and leaf arrays over a scene (lib/kdtree/build.c). */
kdrt_status kdrt__tree_build(kdrt_scene *scene, const kdrt_build_options *options, kdrt_tree **out);

/* Compute the statistics of a tree from its arrays (shared by build and load). */
void kdrt__tree_compute_stats(kdrt_tree *tree);

void kdrt__tree_free(kdrt_tree *tree);

#endif
