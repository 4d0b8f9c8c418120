/* bench_rays.c - ray query throughput of the kD-tree, against Embree 3 when it is available.
 *
 *     bench_rays [options] SCENE.obj[.gz] ...
 *       --size N        image of N x N primary rays (default 512)
 *       --runs N        timed runs per figure, after one warm-up; the median is reported (5)
 *       --view outside  camera outside the bounding box looking at its centre (default), at
 *                       zoom times the distance where the box's bounding sphere fills the view;
 *                       "inside": at the centre, for interiors (sibenik, sponza)
 *       --zoom F        distance factor of the outside view (default 0.5: the object fills the
 *                       image)
 *       --leaks N       rays aimed at vertices and edges of the (closed) mesh for leak counts
 *                       (default 30000; 0 = skip)
 *       --cost-traversal F, --cost-intersect F, --empty-bonus F, --max-depth N
 *                       build options other than kdrt_build_options_init's
 *       --no-embree     do not compare with Embree
 *       --json          one JSON object per scene instead of the table
 *
 * Figures: build time, bytes per triangle, Mrays/s (1 thread: per CPU-second of the calling
 * thread; 2 threads: wall clock) of closest hit (kdrt_tree_intersect) and any
 * hit (kdrt_tree_occluded, on shadow rays from the primary hit points to a point light) on 1
 * and 2 threads, calling the single-ray API from an OpenMP loop ("single") and the batch API;
 * the same for both triangle tests (watertight = default, Wald projection) through the internal
 * traversal; Embree's rtcIntersect1 / rtcOccluded1 on the same rays (build quality high, scene
 * flags NONE and ROBUST), with the ratio libkdrt / Embree and the agreement of the hits.
 * Leak counts: rays from outside aimed exactly at a vertex, an edge midpoint or a point along a
 * shared edge, approaching from a direction on the outer side of every incident face; a leak is
 * a miss or a first hit beyond the aimed-at point. Vertices on open boundaries (and edges ending
 * at one) are not aimed at, so open meshes such as the bunny count only their closed part.
 *
 * This links the internal static library (for the Wald comparison); the public queries are
 * what is timed as libkdrt. */
#define _POSIX_C_SOURCE 200809L
#include "kdrt.h"
#include "kdtree/kdtree.h"
#include "kdtree/traverse.h"
#include "kdtree/triangle.h"
#include "bench_common.h"

#include <math.h>
#include <omp.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#ifdef KDRT_HAVE_EMBREE
#  include <embree3/rtcore.h>
#endif

static double now(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

static int cmp_double(const void *a, const void *b)
{
    double x = *(const double *)a, y = *(const double *)b;
    return x < y ? -1 : x > y;
}

typedef struct options {
    int size, runs, inside, leaks, embree, json;
    float zoom;
    float cost_traversal, cost_intersect, empty_bonus; /* build overrides; 0 = default */
    int max_depth;
} options;

typedef struct ray_set {
    size_t n;
    kdrt_ray *rays;
    float *org, *dir; /* SoA copies for the batch API */
    float *tnear, *tfar;
} ray_set;

static void ray_set_alloc(ray_set *s, size_t n)
{
    s->n = n;
    s->rays = malloc(n * sizeof *s->rays);
    s->org = malloc(3 * n * sizeof(float));
    s->dir = malloc(3 * n * sizeof(float));
    s->tnear = malloc(n * sizeof(float));
    s->tfar = malloc(n * sizeof(float));
    if (!s->rays || !s->org || !s->dir || !s->tnear || !s->tfar) {
        fprintf(stderr, "bench_rays: out of memory\n");
        exit(1);
    }
}

static void ray_set_soa(ray_set *s)
{
    for (size_t i = 0; i < s->n; i++) {
        memcpy(&s->org[3 * i], s->rays[i].org, 3 * sizeof(float));
        memcpy(&s->dir[3 * i], s->rays[i].dir, 3 * sizeof(float));
        s->tnear[i] = s->rays[i].tnear;
        s->tfar[i] = s->rays[i].tfar;
    }
}

static void ray_set_free(ray_set *s)
{
    free(s->rays);
    free(s->org);
    free(s->dir);
    free(s->tnear);
    free(s->tfar);
}

static void normalize(float v[3])
{
    float l = sqrtf(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
    for (int a = 0; a < 3; a++) v[a] /= l;
}

static void cross(const float a[3], const float b[3], float c[3])
{
    c[0] = a[1] * b[2] - a[2] * b[1];
    c[1] = a[2] * b[0] - a[0] * b[2];
    c[2] = a[0] * b[1] - a[1] * b[0];
}

/* Pinhole camera: outside, 45 degree vertical field of view, at the distance where the box's
 * bounding sphere just fills the view height; inside, at the centre with 70 degrees. */
static void primary_rays(const kdrt_tree_stats *st, const float lo[3], const float hi[3], const options *o,
                         ray_set *s, float eye_out[3])
{
    (void)st;
    float c[3], r2 = 0;
    for (int a = 0; a < 3; a++) {
        c[a] = 0.5f * (lo[a] + hi[a]);
        r2 += 0.25f * (hi[a] - lo[a]) * (hi[a] - lo[a]);
    }
    float radius = sqrtf(r2);
    float fwd[3], eye[3];
    float fov = o->inside ? 70.0f : 45.0f;
    float tan_half = tanf(0.5f * fov * 3.14159265f / 180.0f);
    if (o->inside) {
        float f[3] = {-1.0f, -0.15f, 0.05f};
        memcpy(fwd, f, sizeof f);
        normalize(fwd);
        memcpy(eye, c, sizeof eye);
    } else {
        float back[3] = {0.15f, 0.2f, 1.0f};
        normalize(back);
        float dist = o->zoom * radius / tan_half;
        for (int a = 0; a < 3; a++) {
            eye[a] = c[a] + dist * back[a];
            fwd[a] = -back[a];
        }
    }
    float up0[3] = {0, 1, 0}, right[3], up[3];
    cross(fwd, up0, right);
    normalize(right);
    cross(right, fwd, up);
    size_t w = (size_t)o->size;
    ray_set_alloc(s, w * w);
    for (size_t y = 0; y < w; y++)
        for (size_t x = 0; x < w; x++) {
            float px = (2.0f * ((float)x + 0.5f) / (float)w - 1.0f) * tan_half;
            float py = (1.0f - 2.0f * ((float)y + 0.5f) / (float)w) * tan_half;
            kdrt_ray *r = &s->rays[y * w + x];
            for (int a = 0; a < 3; a++) {
                r->org[a] = eye[a];
                r->dir[a] = fwd[a] + px * right[a] + py * up[a];
            }
            r->tnear = 0.0f;
            r->tfar = INFINITY;
        }
    ray_set_soa(s);
    memcpy(eye_out, eye, sizeof eye);
}

/* Shadow rays from the primary hit points to a point light: above and behind the camera for
 * the outside view, a little above the camera for the inside view. */
static void shadow_rays(const ray_set *prim, const kdrt_hit *hits, const float eye[3], const float lo[3],
                        const float hi[3], int inside, ray_set *s)
{
    size_t n = 0;
    for (size_t i = 0; i < prim->n; i++) n += hits[i].prim != KDRT_INVALID_ID;
    ray_set_alloc(s, n ? n : 1);
    s->n = n;
    float light[3];
    for (int a = 0; a < 3; a++)
        light[a] = inside ? eye[a] + (a == 1 ? 0.1f * (hi[1] - lo[1]) : 0.0f)
                          : eye[a] + (a == 1 ? 0.5f * (hi[1] - lo[1]) : 0.25f * (hi[a] - lo[a]));
    size_t k = 0;
    for (size_t i = 0; i < prim->n; i++) {
        if (hits[i].prim == KDRT_INVALID_ID) continue;
        kdrt_ray *r = &s->rays[k++];
        for (int a = 0; a < 3; a++) {
            r->org[a] = prim->rays[i].org[a] + hits[i].t * prim->rays[i].dir[a];
            r->dir[a] = light[a] - r->org[a];
        }
        r->tnear = 1e-4f; /* leave the surface (in units of the distance to the light) */
        r->tfar = 1.0f;
    }
    ray_set_soa(s);
}

/* ------------------------------------------------------------------------------------------ */
/* Tracers                                                                                     */
/* ------------------------------------------------------------------------------------------ */

typedef enum tracer {
    KD_SINGLE,      /* kdrt_tree_intersect / kdrt_tree_occluded in an OpenMP loop */
    KD_BATCH,       /* kdrt_tree_intersect_batch / kdrt_tree_occluded_batch */
    KD_WALD,        /* internal traversal with the Wald projection test records */
    EMBREE,         /* rtcIntersect1 / rtcOccluded1, RTC_SCENE_FLAG_NONE */
    EMBREE_ROBUST,  /* the same, RTC_SCENE_FLAG_ROBUST */
    TRACER_COUNT
} tracer;

static const char *tracer_names[TRACER_COUNT] = {"libkdrt single", "libkdrt batch", "libkdrt Wald test",
                                                  "Embree", "Embree robust"};

typedef struct context {
    const kdrt_tree *tree;
    const kdrt__tri *wald;
#ifdef KDRT_HAVE_EMBREE
    RTCScene embree[2];
#endif
    int have_embree;
} context;

static int tracer_available(const context *c, tracer t)
{
    return t < EMBREE || c->have_embree;
}

/* Trace all rays; closest hits into hits[] (prim, t) or occlusion into occ[]. */
static void trace(const context *c, tracer t, int any, const ray_set *s, int threads, kdrt_hit *hits,
                  uint8_t *occ)
{
    const long n = (long)s->n;
    if (t == KD_BATCH) {
        kdrt_ray_batch b = {s->n, s->org, s->dir, s->tnear, s->tfar, 0.0f, 0.0f};
        static float *tb;
        static uint32_t *pb;
        static size_t cap;
        if (any) {
            kdrt_tree_occluded_batch(c->tree, &b, occ, threads);
            return;
        }
        if (cap < s->n) {
            free(tb);
            free(pb);
            tb = malloc(s->n * sizeof *tb);
            pb = malloc(s->n * sizeof *pb);
            cap = s->n;
        }
        kdrt_tree_intersect_batch(c->tree, &b, tb, pb, NULL, NULL, threads);
        for (long i = 0; i < n; i++) {
            hits[i].t = tb[i];
            hits[i].prim = pb[i];
        }
        return;
    }
#pragma omp parallel for schedule(dynamic, 256) num_threads(threads)
    for (long i = 0; i < n; i++) {
        const kdrt_ray *r = &s->rays[i];
        switch (t) {
        case KD_SINGLE:
            if (any) {
                int32_t o;
                kdrt_tree_occluded(c->tree, r, &o);
                occ[i] = (uint8_t)o;
            } else {
                kdrt_tree_intersect(c->tree, r, &hits[i]);
            }
            break;
        case KD_WALD:
            if (any) occ[i] = (uint8_t)kdrt__occluded_with(c->tree, c->wald, KDRT__TRI_WALD, r);
            else kdrt__intersect_with(c->tree, c->wald, KDRT__TRI_WALD, r, &hits[i]);
            break;
#ifdef KDRT_HAVE_EMBREE
        case EMBREE:
        case EMBREE_ROBUST: {
            RTCScene scene = c->embree[t == EMBREE_ROBUST];
            struct RTCIntersectContext ictx;
            rtcInitIntersectContext(&ictx);
            if (any) {
                struct RTCRay ray;
                kdrt_bench_embree_ray(&ray, r, 0);
                rtcOccluded1(scene, &ictx, &ray);
                occ[i] = ray.tfar == -INFINITY;
            } else {
                struct RTCRayHit rh;
                kdrt_bench_embree_ray(&rh.ray, r, 0);
                rh.hit.geomID = RTC_INVALID_GEOMETRY_ID;
                rh.hit.instID[0] = RTC_INVALID_GEOMETRY_ID;
                rtcIntersect1(scene, &ictx, &rh);
                int found = rh.hit.geomID != RTC_INVALID_GEOMETRY_ID;
                hits[i].t = found ? rh.ray.tfar : INFINITY;
                hits[i].prim = found ? rh.hit.primID : KDRT_INVALID_ID;
                hits[i].u = rh.hit.u;
                hits[i].v = rh.hit.v;
            }
            break;
        }
#endif
        default: break;
        }
    }
}

static double thread_cpu_now(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

/* Median Mrays/s of runs timed runs after one warm-up. One thread is timed by the calling
 * thread's CPU time (every 1-thread tracer runs on the calling thread), which stays meaningful
 * on a shared machine; two threads by wall-clock time. */
static double measure(const context *c, tracer t, int any, const ray_set *s, int threads, int runs,
                      kdrt_hit *hits, uint8_t *occ)
{
    double times[64];
    double (*clock_fn)(void) = threads == 1 ? thread_cpu_now : now;
    if (runs > 64) runs = 64;
    trace(c, t, any, s, threads, hits, occ);
    for (int i = 0; i < runs; i++) {
        double t0 = clock_fn();
        trace(c, t, any, s, threads, hits, occ);
        times[i] = clock_fn() - t0;
    }
    qsort(times, (size_t)runs, sizeof times[0], cmp_double);
    return (double)s->n / times[runs / 2] * 1e-6;
}

/* ------------------------------------------------------------------------------------------ */
/* Leak rays (as in tests/unit/test_traverse.c)                                                */
/* ------------------------------------------------------------------------------------------ */

typedef struct edge_rec { uint32_t a, b, face; } edge_rec;
static int edge_cmp(const void *x, const void *y)
{
    const edge_rec *p = x, *q = y;
    if (p->a != q->a) return p->a < q->a ? -1 : 1;
    if (p->b != q->b) return p->b < q->b ? -1 : 1;
    return 0;
}

static uint64_t rng_state = 88172645463325252ull;
static uint32_t rng_u32(void)
{
    rng_state ^= rng_state << 13;
    rng_state ^= rng_state >> 7;
    rng_state ^= rng_state << 17;
    return (uint32_t)(rng_state >> 16);
}
static float rng_float(void) { return (float)(rng_u32() >> 8) * (1.0f / 16777216.0f); }

/* Rays aimed at vertices (1/3) and at edge midpoints and points along shared edges (2/3); each
 * hits its target at t = 1. */
static void leak_rays(const kdrt_scene *scene, size_t count, ray_set *s)
{
    kdrt_scene_info info;
    kdrt_scene_get_info(scene, &info);
    const float *pos;
    const uint32_t *idx;
    kdrt_scene_get_arrays(scene, &pos, &idx);
    size_t nt = (size_t)info.triangle_count, nv = (size_t)info.vertex_count;
    double (*fn)[3] = malloc(nt * sizeof *fn), (*vn)[3] = calloc(nv, sizeof *vn);
    double *vmin = malloc(nv * sizeof *vmin);
    edge_rec *edges = malloc(3 * nt * sizeof *edges);
    float lo[3] = {INFINITY, INFINITY, INFINITY}, hi[3] = {-INFINITY, -INFINITY, -INFINITY};
    for (size_t f = 0; f < nt; f++) {
        const float *v[3];
        for (int k = 0; k < 3; k++) v[k] = &pos[3 * (size_t)idx[3 * f + k]];
        double e1[3], e2[3], *n = fn[f];
        for (int a = 0; a < 3; a++) {
            e1[a] = (double)v[1][a] - v[0][a];
            e2[a] = (double)v[2][a] - v[0][a];
            for (int k = 0; k < 3; k++) {
                lo[a] = fminf(lo[a], v[k][a]);
                hi[a] = fmaxf(hi[a], v[k][a]);
            }
        }
        n[0] = e1[1] * e2[2] - e1[2] * e2[1];
        n[1] = e1[2] * e2[0] - e1[0] * e2[2];
        n[2] = e1[0] * e2[1] - e1[1] * e2[0];
        double len = sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2]);
        for (int a = 0; a < 3; a++) n[a] = len > 0 ? n[a] / len : 0;
        for (int k = 0; k < 3; k++) {
            uint32_t a = idx[3 * f + k], b = idx[3 * f + (k + 1) % 3];
            for (int c = 0; c < 3; c++) vn[a][c] += n[c];
            edges[3 * f + k] = (edge_rec){a < b ? a : b, a < b ? b : a, (uint32_t)f};
        }
    }
    for (size_t i = 0; i < nv; i++) {
        double len = sqrt(vn[i][0] * vn[i][0] + vn[i][1] * vn[i][1] + vn[i][2] * vn[i][2]);
        for (int c = 0; c < 3; c++) vn[i][c] = len > 0 ? vn[i][c] / len : 0;
        vmin[i] = len > 0 ? 1.0 : -1.0;
    }
    for (size_t f = 0; f < nt; f++)
        for (int k = 0; k < 3; k++) {
            uint32_t a = idx[3 * f + k];
            double d = vn[a][0] * fn[f][0] + vn[a][1] * fn[f][1] + vn[a][2] * fn[f][2];
            if (d < vmin[a]) vmin[a] = d;
        }
    qsort(edges, 3 * nt, sizeof *edges, edge_cmp);
    /* Vertices on an open boundary or a non-manifold edge (an edge without exactly two faces):
     * a ray aimed at them, or along an edge ending there, may pass the mesh legitimately (the
     * bunny has holes), so they are not targets. */
    unsigned char *open = calloc(nv, 1);
    for (size_t e = 0; e < 3 * nt;) {
        size_t run = 1;
        while (e + run < 3 * nt && edge_cmp(&edges[e], &edges[e + run]) == 0) run++;
        if (run != 2) open[edges[e].a] = open[edges[e].b] = 1;
        e += run;
    }
    float r2 = 0;
    for (int a = 0; a < 3; a++) r2 += 0.25f * (hi[a] - lo[a]) * (hi[a] - lo[a]);
    float rad = sqrtf(r2);
    ray_set_alloc(s, count);
    size_t k = 0;
    for (size_t i = 0; k < count && i < 4 * count; i++) {
        float target[3];
        double n[3];
        int ok = 0;
        if (k % 3 == 0) {
            uint32_t v = rng_u32() % (uint32_t)nv;
            if (vmin[v] > 0.05 && !open[v]) {
                for (int a = 0; a < 3; a++) {
                    target[a] = pos[3 * (size_t)v + a];
                    n[a] = vn[v][a];
                }
                ok = 1;
            }
        } else {
            size_t e = rng_u32() % (uint32_t)(3 * nt);
            while (e > 0 && edge_cmp(&edges[e - 1], &edges[e]) == 0) e--;
            if (e + 1 < 3 * nt && edge_cmp(&edges[e], &edges[e + 1]) == 0 &&
                (e + 2 >= 3 * nt || edge_cmp(&edges[e], &edges[e + 2]) != 0) &&
                !open[edges[e].a] && !open[edges[e].b]) {
                const double *n1 = fn[edges[e].face], *n2 = fn[edges[e + 1].face];
                double len = 0;
                for (int a = 0; a < 3; a++) {
                    n[a] = n1[a] + n2[a];
                    len += n[a] * n[a];
                }
                len = sqrt(len);
                if (len > 0) {
                    for (int a = 0; a < 3; a++) n[a] /= len;
                    if (n[0] * n1[0] + n[1] * n1[1] + n[2] * n1[2] > 0.05) {
                        float sp = (k % 3 == 1) ? 0.5f : rng_float();
                        const float *pa = &pos[3 * (size_t)edges[e].a], *pb = &pos[3 * (size_t)edges[e].b];
                        for (int a = 0; a < 3; a++) target[a] = pa[a] + sp * (pb[a] - pa[a]);
                        ok = 1;
                    }
                }
            }
        }
        if (!ok) continue;
        float dist = rad * (0.01f + 0.99f * rng_float());
        kdrt_ray *r = &s->rays[k++];
        for (int a = 0; a < 3; a++) {
            r->org[a] = target[a] + (float)(dist * n[a]);
            r->dir[a] = target[a] - r->org[a];
        }
        r->tnear = 0.0f;
        r->tfar = INFINITY;
    }
    s->n = k;
    ray_set_soa(s);
    free(fn);
    free(vn);
    free(vmin);
    free(open);
    free(edges);
}

static size_t count_leaks(const ray_set *s, const kdrt_hit *hits)
{
    size_t leaks = 0;
    for (size_t i = 0; i < s->n; i++) leaks += hits[i].prim == KDRT_INVALID_ID || hits[i].t > 1.0f + 1e-5f;
    return leaks;
}

/* ------------------------------------------------------------------------------------------ */
/* Embree                                                                                      */
/* ------------------------------------------------------------------------------------------ */

#ifdef KDRT_HAVE_EMBREE
static RTCScene embree_scene(RTCDevice dev, const kdrt_scene *scene, int robust, double *build_s)
{
    double t0 = now();
    RTCScene s = kdrt_bench_embree_scene(dev, scene, robust ? RTC_SCENE_FLAG_ROBUST : RTC_SCENE_FLAG_NONE);
    *build_s = now() - t0;
    return s;
}
#endif

/* ------------------------------------------------------------------------------------------ */

static int bench_scene(const char *path, const options *o, int first)
{
    kdrt_scene *scene = NULL;
    double t0 = now();
    if (kdrt_scene_load(path, NULL, &scene) != KDRT_OK) {
        fprintf(stderr, "bench_rays: %s: %s\n", path, kdrt_last_error());
        return 1;
    }
    double load_s = now() - t0;
    kdrt_build_options bo;
    kdrt_build_options_init(&bo);
    bo.threads = 2;
    if (o->cost_traversal > 0) bo.cost_traversal = o->cost_traversal;
    if (o->cost_intersect > 0) bo.cost_intersect = o->cost_intersect;
    if (o->empty_bonus >= 0) bo.empty_bonus = o->empty_bonus;
    if (o->max_depth > 0) bo.max_depth = (uint32_t)o->max_depth;
    kdrt_tree *tree = NULL;
    t0 = now();
    if (kdrt_tree_build(scene, &bo, &tree) != KDRT_OK) {
        fprintf(stderr, "bench_rays: %s: build: %s\n", path, kdrt_last_error());
        return 1;
    }
    double build_s = now() - t0;
    kdrt_tree_stats st;
    kdrt_tree_get_stats(tree, &st);

    context c;
    memset(&c, 0, sizeof c);
    c.tree = tree;
    kdrt__tri *wald = NULL;
    kdrt__tris_build_as(scene, KDRT__TRI_WALD, &wald);
    c.wald = wald;
    double embree_build_s[2] = {0, 0};
#ifdef KDRT_HAVE_EMBREE
    RTCDevice dev = NULL;
    if (o->embree) {
        dev = rtcNewDevice("threads=2");
        if (dev) {
            c.embree[0] = embree_scene(dev, scene, 0, &embree_build_s[0]);
            c.embree[1] = embree_scene(dev, scene, 1, &embree_build_s[1]);
            c.have_embree = 1;
        }
    }
#endif

    ray_set prim, shadow, leak;
    float eye[3];
    primary_rays(&st, tree->bounds_min, tree->bounds_max, o, &prim, eye);
    kdrt_hit *hits = malloc(prim.n * sizeof *hits), *ref = malloc(prim.n * sizeof *ref);
    uint8_t *occ = malloc(prim.n), *occ_ref = malloc(prim.n);
    trace(&c, KD_SINGLE, 0, &prim, 2, ref, NULL);
    size_t nhit = 0;
    for (size_t i = 0; i < prim.n; i++) nhit += ref[i].prim != KDRT_INVALID_ID;
    shadow_rays(&prim, ref, eye, tree->bounds_min, tree->bounds_max, o->inside, &shadow);
    trace(&c, KD_SINGLE, 1, &shadow, 2, NULL, occ_ref);
    size_t nocc = 0;
    for (size_t i = 0; i < shadow.n; i++) nocc += occ_ref[i];

    /* [tracer][any][threads-1] */
    double mrays[TRACER_COUNT][2][2];
    size_t same_hit[TRACER_COUNT], same_prim[TRACER_COUNT], same_occ[TRACER_COUNT];
    size_t leaks[TRACER_COUNT], leak_rays_n = 0;
    memset(mrays, 0, sizeof mrays);
    if (o->leaks > 0) {
        leak_rays(scene, (size_t)o->leaks, &leak);
        leak_rays_n = leak.n;
    }
    for (int t = 0; t < TRACER_COUNT; t++) {
        same_hit[t] = same_prim[t] = same_occ[t] = leaks[t] = 0;
        if (!tracer_available(&c, (tracer)t)) continue;
        for (int th = 1; th <= 2; th++) {
            mrays[t][0][th - 1] = measure(&c, (tracer)t, 0, &prim, th, o->runs, hits, NULL);
            mrays[t][1][th - 1] = measure(&c, (tracer)t, 1, &shadow, th, o->runs, NULL, occ);
        }
        trace(&c, (tracer)t, 0, &prim, 2, hits, NULL);
        for (size_t i = 0; i < prim.n; i++) {
            int a = hits[i].prim != KDRT_INVALID_ID, b = ref[i].prim != KDRT_INVALID_ID;
            same_hit[t] += a == b;
            same_prim[t] += a && b && hits[i].prim == ref[i].prim;
        }
        trace(&c, (tracer)t, 1, &shadow, 2, NULL, occ);
        for (size_t i = 0; i < shadow.n; i++) same_occ[t] += occ[i] == occ_ref[i];
        if (o->leaks > 0 && t != KD_BATCH) {
            kdrt_hit *lh = malloc((leak.n ? leak.n : 1) * sizeof *lh);
            trace(&c, (tracer)t, 0, &leak, 2, lh, NULL);
            leaks[t] = count_leaks(&leak, lh);
            free(lh);
        }
    }
    if (o->leaks > 0) leaks[KD_BATCH] = leaks[KD_SINGLE];

    double bytes_per_tri = st.triangle_refs ? (double)st.bytes / (double)tree->triangle_count : 0.0;
    const char *name = strrchr(path, '/') ? strrchr(path, '/') + 1 : path;
    if (o->json) {
        printf("%s{\"scene\": \"%s\", \"triangles\": %u, \"load_s\": %.4f, \"build_s\": %.4f, "
               "\"bytes_per_triangle\": %.2f, \"nodes\": %llu, \"leaves\": %llu, \"max_depth\": %u, "
               "\"refs_per_triangle\": %.3f, \"sah_cost\": %.3f, \"rays\": %zu, \"hit_fraction\": %.4f, "
               "\"shadow_rays\": %zu, \"occluded_fraction\": %.4f, \"view\": \"%s\", \"leak_rays\": %zu, "
               "\"embree_build_s\": [%.4f, %.4f], \"tracers\": [",
               first ? "" : ",\n", name, tree->triangle_count, load_s, build_s, bytes_per_tri,
               (unsigned long long)st.node_count, (unsigned long long)st.leaf_count, st.max_depth,
               (double)st.triangle_refs / (double)(tree->triangle_count ? tree->triangle_count : 1),
               st.sah_cost, prim.n, (double)nhit / (double)prim.n, shadow.n,
               shadow.n ? (double)nocc / (double)shadow.n : 0.0, o->inside ? "inside" : "outside",
               leak_rays_n, embree_build_s[0], embree_build_s[1]);
        int k = 0;
        for (int t = 0; t < TRACER_COUNT; t++) {
            if (!tracer_available(&c, (tracer)t)) continue;
            printf("%s{\"name\": \"%s\", \"closest_mrays\": [%.3f, %.3f], \"any_mrays\": [%.3f, %.3f], "
                   "\"same_hit\": %zu, \"same_prim\": %zu, \"same_occluded\": %zu, \"leaks\": %zu}",
                   k++ ? ", " : "", tracer_names[t], mrays[t][0][0], mrays[t][0][1], mrays[t][1][0],
                   mrays[t][1][1], same_hit[t], same_prim[t], same_occ[t], leaks[t]);
        }
        printf("]}");
    } else {
        printf("\n%s: %u triangles, load %.2f s, build %.3f s (2 threads), %.1f bytes/triangle, "
               "%.2f refs/triangle, depth %u, SAH cost %.2f\n",
               name, tree->triangle_count, load_s, build_s, bytes_per_tri,
               (double)st.triangle_refs / (double)(tree->triangle_count ? tree->triangle_count : 1),
               st.max_depth, st.sah_cost);
        printf("  %zu primary rays (%s view), %.1f%% hit; %zu shadow rays, %.1f%% occluded",
               prim.n, o->inside ? "inside" : "outside", 100.0 * (double)nhit / (double)prim.n, shadow.n,
               shadow.n ? 100.0 * (double)nocc / (double)shadow.n : 0.0);
        if (c.have_embree) printf("; Embree build %.3f s (robust %.3f s)", embree_build_s[0], embree_build_s[1]);
        printf("\n  %-18s %10s %10s %10s %10s   %-13s %s\n", "Mrays/s", "closest 1T", "closest 2T", "any 1T",
               "any 2T", "agree hit/prim", o->leaks > 0 ? "leaks" : "");
        for (int t = 0; t < TRACER_COUNT; t++) {
            if (!tracer_available(&c, (tracer)t)) continue;
            printf("  %-18s %10.2f %10.2f %10.2f %10.2f   %5.1f%%/%5.1f%%", tracer_names[t], mrays[t][0][0],
                   mrays[t][0][1], mrays[t][1][0], mrays[t][1][1], 100.0 * (double)same_hit[t] / (double)prim.n,
                   nhit ? 100.0 * (double)same_prim[t] / (double)nhit : 0.0);
            if (o->leaks > 0) printf("  %zu/%zu (%.2f%%)", leaks[t], leak_rays_n,
                                     leak_rays_n ? 100.0 * (double)leaks[t] / (double)leak_rays_n : 0.0);
            printf("\n");
        }
        for (int e = EMBREE; e <= EMBREE_ROBUST; e++) {
            if (!tracer_available(&c, (tracer)e)) continue;
            printf("  %-18s %10.3f %10.3f %10.3f %10.3f\n", e == EMBREE ? "ratio kdrt/Embree" : "ratio kdrt/robust",
                   mrays[KD_SINGLE][0][0] / mrays[e][0][0], mrays[KD_SINGLE][0][1] / mrays[e][0][1],
                   mrays[KD_SINGLE][1][0] / mrays[e][1][0], mrays[KD_SINGLE][1][1] / mrays[e][1][1]);
        }
        fflush(stdout);
    }

    free(hits);
    free(ref);
    free(occ);
    free(occ_ref);
    ray_set_free(&prim);
    ray_set_free(&shadow);
    if (o->leaks > 0) ray_set_free(&leak);
#ifdef KDRT_HAVE_EMBREE
    if (c.have_embree) {
        rtcReleaseScene(c.embree[0]);
        rtcReleaseScene(c.embree[1]);
    }
    if (dev) rtcReleaseDevice(dev);
#endif
    kdrt__aligned_free(wald);
    kdrt_tree_release(tree);
    kdrt_scene_release(scene);
    return 0;
}

int main(int argc, char **argv)
{
    options o = {512, 5, 0, 30000, 1, 0, 0.5f, 0.0f, 0.0f, -1.0f, 0};
    int nfiles = 0, status = 0;
    const char *files[256];
    for (int i = 1; i < argc; i++) {
        if (!strcmp(argv[i], "--size") && i + 1 < argc) o.size = atoi(argv[++i]);
        else if (!strcmp(argv[i], "--runs") && i + 1 < argc) o.runs = atoi(argv[++i]);
        else if (!strcmp(argv[i], "--leaks") && i + 1 < argc) o.leaks = atoi(argv[++i]);
        else if (!strcmp(argv[i], "--cost-traversal") && i + 1 < argc) o.cost_traversal = (float)atof(argv[++i]);
        else if (!strcmp(argv[i], "--cost-intersect") && i + 1 < argc) o.cost_intersect = (float)atof(argv[++i]);
        else if (!strcmp(argv[i], "--empty-bonus") && i + 1 < argc) o.empty_bonus = (float)atof(argv[++i]);
        else if (!strcmp(argv[i], "--max-depth") && i + 1 < argc) o.max_depth = atoi(argv[++i]);
        else if (!strcmp(argv[i], "--zoom") && i + 1 < argc) o.zoom = (float)atof(argv[++i]);
        else if (!strcmp(argv[i], "--view") && i + 1 < argc) o.inside = !strcmp(argv[++i], "inside");
        else if (!strcmp(argv[i], "--no-embree")) o.embree = 0;
        else if (!strcmp(argv[i], "--json")) o.json = 1;
        else if (argv[i][0] == '-') {
            fprintf(stderr, "usage: bench_rays [--size N] [--runs N] [--view outside|inside] [--zoom F] [--leaks N] "
                            "[--cost-traversal F] [--cost-intersect F] [--empty-bonus F] [--max-depth N] [--no-embree] [--json] SCENE.obj ...\n");
            return 2;
        } else if (nfiles < 256) files[nfiles++] = argv[i];
    }
    if (nfiles == 0 || o.size <= 0 || o.runs <= 0) {
        fprintf(stderr, "bench_rays: no scene given (see the header of tests/bench/bench_rays.c)\n");
        return 2;
    }
#ifndef KDRT_HAVE_EMBREE
    if (!o.json) printf("(built without Embree: no comparison)\n");
#endif
    if (o.json) printf("[");
    for (int i = 0; i < nfiles; i++) status |= bench_scene(files[i], &o, i == 0);
    if (o.json) printf("]\n");
    return status;
}
