/* tree.c - public kD-tree build entry points: option defaults, argument checks, lifetime. */
#include "kdtree/kdtree.h"

#include <math.h>
#include <string.h>

/* Defaults, chosen by measurement (tools-less: tests/unit/test_build.c builds the trees; the
 * figures and the command are in BENCHMARKS.md, "Build options"):
 * see the comment block in kdrt_build_options_init below. */
void kdrt_build_options_init(kdrt_build_options *o)
{
    if (!o) return;
    memset(o, 0, sizeof *o);
    /* Measured on bunny (69k) and dragon (100k), see BENCHMARKS.md "Build options". */
    o->cost_traversal = 1.0f;
    o->cost_intersect = 1.5f;
    o->empty_bonus = 0.2f;
    o->max_depth = 0;
    o->min_leaf_size = 0;
    o->threads = 0;
    o->progress = NULL;
    o->progress_user = NULL;
}

static bool positive_finite(float x) { return x > 0.0f && x < INFINITY; }

kdrt_status kdrt_tree_build(kdrt_scene *scene, const kdrt_build_options *options, kdrt_tree **out)
{
    if (out) *out = NULL;
    if (!scene || !out) return kdrt__fail(KDRT_ERR_INVALID_ARGUMENT, "kdrt_tree_build: NULL scene or out");
    kdrt_build_options o;
    if (options) o = *options;
    else kdrt_build_options_init(&o);
    if (!positive_finite(o.cost_traversal) || !positive_finite(o.cost_intersect))
        return kdrt__fail(KDRT_ERR_INVALID_ARGUMENT,
                          "kdrt_tree_build: costs must be positive and finite (traversal %g, intersect %g)",
                          (double)o.cost_traversal, (double)o.cost_intersect);
    if (!(o.empty_bonus >= 0.0f && o.empty_bonus < 1.0f))
        return kdrt__fail(KDRT_ERR_INVALID_ARGUMENT, "kdrt_tree_build: empty_bonus %g outside [0, 1)",
                          (double)o.empty_bonus);
    if (o.max_depth > 64)
        return kdrt__fail(KDRT_ERR_INVALID_ARGUMENT, "kdrt_tree_build: max_depth %u above 64", o.max_depth);
    if (o.threads < 0)
        return kdrt__fail(KDRT_ERR_INVALID_ARGUMENT, "kdrt_tree_build: negative thread count %d", (int)o.threads);
    kdrt_tree *tree = NULL;
    kdrt_status st = kdrt__tree_build(scene, &o, &tree); /* the tree retains the scene */
    if (st != KDRT_OK) return st;
    scene->frozen = true;
    kdrt__clear_error();
    *out = tree;
    return KDRT_OK;
}

void kdrt_tree_retain(kdrt_tree *tree)
{
    if (tree) kdrt__ref_inc(&tree->refs);
}

void kdrt_tree_release(kdrt_tree *tree)
{
    if (tree && kdrt__ref_dec(&tree->refs)) kdrt__tree_free(tree);
}

kdrt_scene *kdrt_tree_scene(const kdrt_tree *tree)
{
    return tree ? tree->scene : NULL;
}

kdrt_status kdrt_tree_get_stats(const kdrt_tree *tree, kdrt_tree_stats *stats)
{
    if (!tree || !stats) return kdrt__fail(KDRT_ERR_INVALID_ARGUMENT, "kdrt_tree_get_stats: NULL argument");
    *stats = tree->stats;
    return KDRT_OK;
}
