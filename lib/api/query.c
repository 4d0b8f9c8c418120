/* api/query.c - public ray queries: argument checks over lib/kdtree/traverse.
 *
 * The single-ray functions are hot paths: on success they neither clear nor write the
 * thread's error detail (kdrt_last_error() keeps whatever it held), and a malformed ray (NaN,
 * zero direction, tnear > tfar) is a miss, not an error. */
#include "kdtree/traverse.h"

#include <math.h>

#define CHECK_ARG(cond, ...) \
    do { if (KDRT__UNLIKELY(!(cond))) return kdrt__fail(KDRT_ERR_INVALID_ARGUMENT, __VA_ARGS__); } while (0)

kdrt_status kdrt_tree_intersect(const kdrt_tree *tree, const kdrt_ray *ray, kdrt_hit *hit)
{
    CHECK_ARG(tree && ray && hit, "kdrt_tree_intersect: %s is NULL",
              !tree ? "tree" : !ray ? "ray" : "hit");
    kdrt__intersect(tree, ray, hit);
    return KDRT_OK;
}

kdrt_status kdrt_tree_occluded(const kdrt_tree *tree, const kdrt_ray *ray, int32_t *occluded)
{
    CHECK_ARG(tree && ray && occluded, "kdrt_tree_occluded: %s is NULL",
              !tree ? "tree" : !ray ? "ray" : "occluded");
    *occluded = kdrt__occluded(tree, ray);
    return KDRT_OK;
}

static kdrt_status check_batch(const char *fn, const kdrt_tree *tree, const kdrt_ray_batch *rays,
                               int32_t threads)
{
    CHECK_ARG(tree, "%s: tree is NULL", fn);
    CHECK_ARG(rays, "%s: rays is NULL", fn);
    CHECK_ARG(rays->count == 0 || (rays->org && rays->dir), "%s: rays.%s is NULL with count %zu",
              fn, rays->org ? "dir" : "org", rays->count);
    CHECK_ARG(rays->count <= (size_t)PTRDIFF_MAX / (3 * sizeof(float)),
              "%s: rays.count %zu too large", fn, rays->count);
    CHECK_ARG(threads >= 0, "%s: threads %d is negative (0 = all cores)", fn, (int)threads);
    return KDRT_OK;
}

static inline void batch_ray(const kdrt_ray_batch *rays, size_t i, kdrt_ray *r)
{
    for (int a = 0; a < 3; a++) {
        r->org[a] = rays->org[3 * i + a];
        r->dir[a] = rays->dir[3 * i + a];
    }
    r->tnear = rays->tnear ? rays->tnear[i] : rays->tnear_all;
    r->tfar = rays->tfar ? rays->tfar[i] : rays->tfar_all;
}

/* Rays are independent, so the schedule cannot change any result; dynamic chunks balance the
 * very uneven cost of rays that hit early against those that cross the whole tree. Consecutive
 * rays go four at a time through the packet walk (kdrt__intersect4), which gives each ray its
 * one-ray hit bit for bit and is faster when neighbours in the batch are coherent (the rays of
 * an image in pixel order; otherwise it falls back to one ray at a time). */
#define BATCH_PACKETS(n) (((n) + 3) / 4)

static int batch_packet(const kdrt_ray_batch *rays, ptrdiff_t p, kdrt_ray r[4])
{
    size_t first = 4 * (size_t)p;
    int lanes = 0;
    for (size_t k = 0; k < 4 && first + k < rays->count; k++) {
        batch_ray(rays, first + k, &r[k]);
        lanes |= 1 << k;
    }
    return lanes;
}

kdrt_status kdrt_tree_intersect_batch(const kdrt_tree *tree, const kdrt_ray_batch *rays, float *t,
                                      uint32_t *prim, float *u, float *v, int32_t threads)
{
    kdrt_status s = check_batch("kdrt_tree_intersect_batch", tree, rays, threads);
    if (s != KDRT_OK) return s;
    const ptrdiff_t n = (ptrdiff_t)BATCH_PACKETS(rays->count);
    const int nt = kdrt__resolve_threads(threads);
#pragma omp parallel for schedule(dynamic, 64) num_threads(nt) if (nt > 1 && n > 256)
    for (ptrdiff_t p = 0; p < n; p++) {
        kdrt_ray r[4];
        kdrt_hit h[4];
        int lanes = batch_packet(rays, p, r);
        kdrt__intersect4(tree, r, lanes, h);
        for (int k = 0; k < 4 && (lanes >> k) & 1; k++) {
            size_t i = 4 * (size_t)p + (size_t)k;
            if (t) t[i] = h[k].t;
            if (prim) prim[i] = h[k].prim;
            if (u) u[i] = h[k].u;
            if (v) v[i] = h[k].v;
        }
    }
    kdrt__clear_error();
    return KDRT_OK;
}

kdrt_status kdrt_tree_occluded_batch(const kdrt_tree *tree, const kdrt_ray_batch *rays,
                                     uint8_t *occluded, int32_t threads)
{
    kdrt_status s = check_batch("kdrt_tree_occluded_batch", tree, rays, threads);
    if (s != KDRT_OK) return s;
    if (!occluded) return KDRT_OK; /* nothing wanted */
    const ptrdiff_t n = (ptrdiff_t)BATCH_PACKETS(rays->count);
    const int nt = kdrt__resolve_threads(threads);
#pragma omp parallel for schedule(dynamic, 64) num_threads(nt) if (nt > 1 && n > 256)
    for (ptrdiff_t p = 0; p < n; p++) {
        kdrt_ray r[4];
        int lanes = batch_packet(rays, p, r);
        int o = kdrt__occluded4(tree, r, lanes);
        for (int k = 0; k < 4 && (lanes >> k) & 1; k++) occluded[4 * (size_t)p + (size_t)k] = (uint8_t)((o >> k) & 1);
    }
    kdrt__clear_error();
    return KDRT_OK;
}
