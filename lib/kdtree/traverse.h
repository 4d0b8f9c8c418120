/* traverse.h - closest-hit and any-hit queries of one ray against a kD-tree.
 *
 * No argument checks and no error reporting: these are the hot paths under the public query
 * functions (lib/api/query.c) and the renderer. A ray with a NaN or infinite component, a zero
 * direction, or tnear > tfar misses. Thread-safe: the tree is only read. */
#ifndef KDRT_TRAVERSE_H
#define KDRT_TRAVERSE_H

#include "kdtree/kdtree.h"
#include "kdtree/triangle.h"

/* Deepest tree the traversal stack holds without falling back to a brute-force loop (which is
 * correct but slow). Builders should cap the depth here. */
#define KDRT__TRAVERSE_STACK 64

/* Closest hit in [ray->tnear, ray->tfar] with the tree's own triangle records. Returns 1 and
 * fills *hit on a hit; on a miss returns 0 and sets hit->t = INFINITY, prim = KDRT_INVALID_ID,
 * u = v = 0. */
int kdrt__intersect(const kdrt_tree *tree, const kdrt_ray *ray, kdrt_hit *hit);

/* 1 when some triangle is hit in [ray->tnear, ray->tfar]. */
int kdrt__occluded(const kdrt_tree *tree, const kdrt_ray *ray);

/* Four rays at once (a packet): the lanes set in `lanes` (bit i: rays[i]) get exactly the
 * result kdrt__intersect / kdrt__occluded gives each alone. Returns the mask of lanes with a hit;
 * intersect4 fills hits[i] of every lane in `lanes` (misses as above). Fastest when the rays
 * are coherent and share their direction signs (otherwise they are traced one by one). */
int kdrt__intersect4(const kdrt_tree *tree, const kdrt_ray *rays, int lanes, kdrt_hit *hits);
int kdrt__occluded4(const kdrt_tree *tree, const kdrt_ray *rays, int lanes);
/* Sixteen rays (four groups of four, lanes 4 g .. 4 g + 3), walked together when they all share
 * their direction signs, else as four packets of four. */
int kdrt__intersect16(const kdrt_tree *tree, const kdrt_ray *rays, int lanes, kdrt_hit *hits);
int kdrt__occluded16(const kdrt_tree *tree, const kdrt_ray *rays, int lanes);
/* Test hook: the packet walk alone for n = 4 or 16 rays (hits untouched for lanes it misses):
 * the lanes hit, or -1 where kdrt__intersect4/16 would fall back (mixed direction signs, stack
 * overflow, no SSE2). */
int kdrt__packet_walk(const kdrt_tree *tree, int any, int n, const kdrt_ray *rays, int lanes, kdrt_hit *hits);

/* The same with a caller-supplied record array built by kdrt__tris_build_as(tree->scene, test),
 * so the benchmark and the tests can compare the triangle tests on one tree. The leaves' triangle
 * indices come from the leaf rows; tris NULL (watertight test only) reads the rows' own records,
 * as kdrt__intersect does. */
int kdrt__intersect_with(const kdrt_tree *tree, const kdrt__tri *tris, kdrt__tri_test test,
                         const kdrt_ray *ray, kdrt_hit *hit);
int kdrt__occluded_with(const kdrt_tree *tree, const kdrt__tri *tris, kdrt__tri_test test,
                        const kdrt_ray *ray);

#endif
