/* tree.c - public kD-tree build entry points: option defaults, argument checks, lifetime. */
#include "kdtree/kdtree.h"

#include <math.h>
#include <string.h>

/* Defaults, chosen by measurement (single thread, closest-hit primary rays of a 256x256 pinhole
 * camera looking down -z at the whole object, min of 7 runs of thread CPU time, the watertight
 * test and the stack traversal of lib/kdtree/traverse.c; machine shared with other jobs, so
 * differences below ~5% are noise). C_T = 1; Mrays/s (nodes, refs) per C_I, empty bonus 0.1:
 *
 *   C_I         0.3          0.45         0.6          0.8          1.0          1.5
 *   bunny      3.54 ( 71k)  3.53 (131k)  3.54 (208k)  3.45 (315k)  3.39 (409k)  3.30 (643k)
 *   dragon     3.15 ( 97k)  3.29 (167k)  3.26 (250k)  3.16 (374k)  3.07 (493k)  2.96 (755k)
 *   sibenik    7.86 ( 60k)  8.38 (103k)  8.60 (152k)  8.95 (216k)
 *
 * and per empty bonus at C_I = 1: 0.0 / 0.1 / 0.2 / 0.3 give 3.41 / 3.42 / 3.26 / 3.10 (bunny)
 * and 3.05 / 3.14 / 2.98 / 2.88 (dragon); 0.5 collapses the tree (sliver cuts of empty space
 * beat real splits and use up the depth budget: 78k nodes, SAH +50%). Rays are flat for C_I in
 * [0.45, 1.0]; the larger values only cost build time (1.0 builds 2x the nodes of 0.6), so the
 * first default was C_T = 1, C_I = 0.6, bonus 0.1.
 *
 * Since leaves test four triangles at once (traverse.c), a triangle test costs less against a
 * traversal step, and C_I was measured again (bench_rays --runs 3 --leaks 0 --cost-intersect X,
 * closest-hit / any-hit ratio to Embree's rtcIntersect1 / rtcOccluded1 on the same rays, 1
 * thread, machine shared with a build; 2-thread figures too noisy to use):
 *
 *   C_I          0.2          0.3          0.4          0.6
 *   bunny        0.569/0.448  0.567/0.446  0.557/0.443  0.521/0.390
 *   dragon       0.617/0.478  0.583/0.468  0.590/0.449  0.544/0.426
 *   sibenik      0.661/0.358  0.687/0.358  0.676/0.379  0.675/0.351
 *   sponza       0.552/0.419  0.646/0.482  0.655/0.512  0.674/0.545
 *   B/triangle   59-62        63-67        67-71        75-86        (bunny..sponza)
 *
 * and on dragon-1600k, closest hit, 512^2 primary rays (a driver over kdrt_tree_intersect),
 * 2.93 / 2.85 / 2.70 / 2.54 Mrays/s for C_I 0.2 / 0.3 / 0.4 / 0.6. Scanned meshes like small
 * C_I, interiors (large triangles) larger ones; 0.3 is within 6% of the best on every scene
 * and builds smaller trees faster.
 *
 * With the leaf rows (lib/kdtree/leafrows.c) a leaf costs less again, and C_I was measured once
 * more: bench_embree_secondary --size 512 --runs 5 --builds 1 --threads-max 1 --brute 0
 * --cost-intersect X (outside view for the meshes, --view inside for the interiors), the three
 * values interleaved, twice; closest-hit ratio to Embree's rtcIntersect1 (best run of each),
 * both passes, and bytes per triangle:
 *
 *   C_I            0.2                0.25               0.3
 *   bunny          0.597/0.594  87    0.592/0.585  94    0.582/0.579 102
 *   dragon         0.666/0.719  89    0.699/0.698  96    0.642/0.653 103
 *   dragon-1600k   0.570/0.644  89    0.573/0.558  96    0.551/0.545 102
 *   sibenik        0.681/0.628  77    0.678/0.683  83    0.685/0.681  88
 *   sponza         0.647/0.634  95    0.656/0.656 104    0.648/0.652 112
 *
 * 0.25 is at least as fast as 0.3 everywhere, 6% less memory, and steadier than 0.2 (the
 * interiors lose with 0.2). Defaults: C_T = 1, C_I = 0.25, bonus 0.1. */
void kdrt_build_options_init(kdrt_build_options *o)
{
    if (!o) return;
    memset(o, 0, sizeof *o);
    o->cost_traversal = 1.0f;
    o->cost_intersect = 0.25f;
    o->empty_bonus = 0.1f;
    o->max_depth = 0;     /* automatic: 8 + 1.3 log2 N */
    o->min_leaf_size = 0; /* the SAH alone decides */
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
