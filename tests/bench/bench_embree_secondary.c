/* bench_embree_secondary.c - libkdrt against Embree 3 on the same rays, primary and secondary,
 * with every timed run written out so that the driver (bench/run.py) reports medians and spread.
 *
 *     bench_embree_secondary [options] SCENE.obj[.gz] ...
 *       --size N          N x N primary rays (default 512)
 *       --runs N          timed runs per figure after the warm-up (default 5)
 *       --warmup N        untimed runs before them (default 1)
 *       --builds N        timed builds of each structure (default 3)
 *       --threads-max P   query thread counts 1..P (default 2)
 *       --view V          outside (default): camera outside the box, the object fills the view;
 *                         inside: at the box centre, for interiors (sibenik, sponza)
 *       --zoom F          distance factor of the outside view (default 0.5)
 *       --cost-intersect C  the tree's C_I (default: kdrt_build_options_init's)
 *       --brute N         budget of double-precision ray/triangle tests for judging the
 *                         disagreements (default 1e9; 0 = do not judge)
 *       --seed S          seed of the bounce directions (default 1)
 *       --dump N          print the first N judged closest-hit disagreements per ray set to
 *                         stderr (ray, both hits, the brute force's closest triangle and t)
 *       --no-embree       libkdrt only
 *
 * Output: one JSON array, one object per scene, on stdout; progress on stderr.
 *
 * Rays. Primary: a pinhole camera filling the image with the object (as bench_rays.c frames it).
 * Secondary: from each primary hit point (found by libkdrt, so both tracers get identical rays)
 * a cosine-distributed diffuse bounce about the geometric normal turned towards the viewer, the
 * origin pushed off the surface by 2^-18 times the triangle's largest coordinate magnitude (the
 * renderer's offset, include/kdrt.h), tnear 0, tfar infinity. Closest hit and any hit are asked
 * of the same ray sets. libkdrt: kdrt_tree_intersect / kdrt_tree_occluded (public, one ray per
 * call) in an OpenMP loop; Embree: rtcIntersect1 / rtcOccluded1 in the same loop, scene built
 * with RTC_BUILD_QUALITY_HIGH and RTC_SCENE_FLAG_NONE on a device of P threads. In each timed run
 * the two tracers alternate which goes first, so slow phases of a shared machine hit both.
 *
 * Agreement (closest hit): same hit/miss, same triangle, t within 1e-5 relative. A ray on which
 * the two differ in any of these is traced again in double precision against every triangle
 * (Moller-Trumbore on the float vertices, promoted; inclusive edges): a tracer is right when its
 * hit/miss matches, and for a hit its triangle is hit in double precision at a t within 1e-5
 * relative of the true closest t (so either of two triangles tied on a shared edge is right) and
 * its t is within 1e-5 of that t too. Any hit: same occluded flag; disagreements judged by a
 * double-precision any-hit. When the disagreements exceed the budget, an evenly spaced subset is
 * judged and the counts say so.
 *
 * Memory: libkdrt's kdrt_tree_stats.bytes (nodes, leaf lists, triangle data); Embree's through
 * rtcSetDeviceMemoryMonitorFunction: bytes held after the commit, minus its copies of the vertex
 * and index buffers (reported separately), and the peak during the build. */
#define _POSIX_C_SOURCE 200809L
#include "kdrt.h"
#include "bench_common.h"

#include <math.h>
#include <omp.h>
#include <stdbool.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#ifdef KDRT_HAVE_EMBREE
#  include <embree3/rtcore.h>
#endif

#define MAX_RUNS 64
#define MAX_THREADS 8
#define KD_PI 3.14159265358979323846

static double now(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

typedef struct options {
    int size, runs, warmup, builds, threads_max, inside, embree, dump;
    float zoom;
    float cost_intersect;   /* 0: the default */
    double brute;
    uint64_t seed;
} options;

typedef struct ray_set {
    size_t n;
    kdrt_ray *rays;
} ray_set;

static void *xmalloc(size_t n)
{
    void *p = malloc(n ? n : 1);
    if (!p) {
        fprintf(stderr, "bench_embree_secondary: out of memory\n");
        exit(1);
    }
    return p;
}

/* xorshift64*, for reproducible bounce directions. */
static uint64_t rng_next(uint64_t *s)
{
    *s ^= *s >> 12;
    *s ^= *s << 25;
    *s ^= *s >> 27;
    return *s * 2685821657736338717ull;
}
static double rng_unit(uint64_t *s) { return (double)(rng_next(s) >> 11) * (1.0 / 9007199254740992.0); }

static void normalize3(double v[3])
{
    double l = sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
    if (l > 0)
        for (int a = 0; a < 3; a++) v[a] /= l;
}

static void cross3(const double a[3], const double b[3], double c[3])
{
    c[0] = a[1] * b[2] - a[2] * b[1];
    c[1] = a[2] * b[0] - a[0] * b[2];
    c[2] = a[0] * b[1] - a[1] * b[0];
}

/* Pinhole camera over the scene box: outside, 45 degrees at zoom times the distance where the
 * bounding sphere fills the view; inside, 70 degrees from the centre. */
static void primary_rays(const float lo[3], const float hi[3], const options *o, ray_set *s)
{
    double c[3], r2 = 0, fwd[3], eye[3];
    for (int a = 0; a < 3; a++) {
        c[a] = 0.5 * ((double)lo[a] + hi[a]);
        r2 += 0.25 * ((double)hi[a] - lo[a]) * ((double)hi[a] - lo[a]);
    }
    double fov = o->inside ? 70.0 : 45.0, tan_half = tan(0.5 * fov * KD_PI / 180.0);
    if (o->inside) {
        double f[3] = {-1.0, -0.15, 0.05};
        memcpy(fwd, f, sizeof f);
        normalize3(fwd);
        memcpy(eye, c, sizeof eye);
    } else {
        double back[3] = {0.15, 0.2, 1.0};
        normalize3(back);
        double dist = o->zoom * sqrt(r2) / tan_half;
        for (int a = 0; a < 3; a++) {
            eye[a] = c[a] + dist * back[a];
            fwd[a] = -back[a];
        }
    }
    double up0[3] = {0, 1, 0}, right[3], up[3];
    cross3(fwd, up0, right);
    normalize3(right);
    cross3(right, fwd, up);
    size_t w = (size_t)o->size;
    s->n = w * w;
    s->rays = xmalloc(s->n * sizeof *s->rays);
    for (size_t y = 0; y < w; y++)
        for (size_t x = 0; x < w; x++) {
            double px = (2.0 * ((double)x + 0.5) / (double)w - 1.0) * tan_half;
            double py = (1.0 - 2.0 * ((double)y + 0.5) / (double)w) * tan_half;
            double d[3];
            for (int a = 0; a < 3; a++) d[a] = fwd[a] + px * right[a] + py * up[a];
            normalize3(d);
            kdrt_ray *r = &s->rays[y * w + x];
            for (int a = 0; a < 3; a++) {
                r->org[a] = (float)eye[a];
                r->dir[a] = (float)d[a];
            }
            r->tnear = 0.0f;
            r->tfar = INFINITY;
        }
}

/* Diffuse bounce rays from the primary hits (see the header). Cosine-weighted directions by
 * Malley's method: a uniform point on the unit disc lifted to the hemisphere. */
static void bounce_rays(const kdrt_scene *scene, const ray_set *prim, const kdrt_hit *hits,
                        uint64_t seed, ray_set *s)
{
    const float *pos;
    const uint32_t *idx;
    kdrt_scene_get_arrays(scene, &pos, &idx);
    size_t n = 0;
    for (size_t i = 0; i < prim->n; i++) n += hits[i].prim != KDRT_INVALID_ID;
    s->n = n;
    s->rays = xmalloc(n * sizeof *s->rays);
    uint64_t rng = seed * 0x9e3779b97f4a7c15ull + 1;
    size_t k = 0;
    for (size_t i = 0; i < prim->n; i++) {
        if (hits[i].prim == KDRT_INVALID_ID) continue;
        const kdrt_ray *r = &prim->rays[i];
        const float *v[3];
        for (int j = 0; j < 3; j++) v[j] = &pos[3 * (size_t)idx[3 * (size_t)hits[i].prim + j]];
        double e1[3], e2[3], nrm[3], p[3], scale = 0;
        for (int a = 0; a < 3; a++) {
            e1[a] = (double)v[1][a] - v[0][a];
            e2[a] = (double)v[2][a] - v[0][a];
            double u = hits[i].u, w = hits[i].v;
            p[a] = (1 - u - w) * v[0][a] + u * v[1][a] + w * v[2][a];
            for (int j = 0; j < 3; j++) scale = fmax(scale, fabs((double)v[j][a]));
        }
        cross3(e1, e2, nrm);
        normalize3(nrm);
        if (nrm[0] * r->dir[0] + nrm[1] * r->dir[1] + nrm[2] * r->dir[2] > 0)
            for (int a = 0; a < 3; a++) nrm[a] = -nrm[a];
        double t1[3], t2[3], helper[3] = {fabs(nrm[0]) < 0.9 ? 1.0 : 0.0, fabs(nrm[0]) < 0.9 ? 0.0 : 1.0, 0.0};
        cross3(nrm, helper, t1);
        normalize3(t1);
        cross3(nrm, t1, t2);
        double rad = sqrt(rng_unit(&rng)), phi = 2.0 * KD_PI * rng_unit(&rng);
        double dx = rad * cos(phi), dy = rad * sin(phi), dz = sqrt(fmax(0.0, 1.0 - dx * dx - dy * dy));
        double off = fmax(ldexp(scale, -18), ldexp(1.0, -100));
        kdrt_ray *q = &s->rays[k++];
        double d[3];
        for (int a = 0; a < 3; a++) d[a] = dx * t1[a] + dy * t2[a] + dz * nrm[a];
        normalize3(d);
        for (int a = 0; a < 3; a++) {
            q->org[a] = (float)(p[a] + off * nrm[a]);
            q->dir[a] = (float)d[a];
        }
        q->tnear = 0.0f;
        q->tfar = INFINITY;
    }
}

/* ------------------------------------------------------------------------------------------ */
/* Tracers                                                                                     */
/* ------------------------------------------------------------------------------------------ */

typedef struct tracers {
    const kdrt_tree *tree;
#ifdef KDRT_HAVE_EMBREE
    RTCScene embree;
#endif
    int have_embree;
} tracers;

/* Trace every ray of s with tracer `which` (0 libkdrt, 1 Embree): closest hits into hits, or
 * occlusion flags into occ when any is set. */
static void trace(const tracers *c, int which, int any, const ray_set *s, int threads, kdrt_hit *hits,
                  uint8_t *occ)
{
    const long n = (long)s->n;
    if (which == 0) {
#pragma omp parallel for schedule(dynamic, 256) num_threads(threads)
        for (long i = 0; i < n; i++) {
            if (any) {
                int32_t o = 0;
                kdrt_tree_occluded(c->tree, &s->rays[i], &o);
                occ[i] = (uint8_t)(o != 0);
            } else {
                kdrt_tree_intersect(c->tree, &s->rays[i], &hits[i]);
            }
        }
        return;
    }
#ifdef KDRT_HAVE_EMBREE
#pragma omp parallel for schedule(dynamic, 256) num_threads(threads)
    for (long i = 0; i < n; i++) {
        const kdrt_ray *r = &s->rays[i];
        struct RTCIntersectContext ictx;
        rtcInitIntersectContext(&ictx);
        if (any) {
            struct RTCRay ray;
            kdrt_bench_embree_ray(&ray, r, 0);
            rtcOccluded1(c->embree, &ictx, &ray);
            occ[i] = ray.tfar == -INFINITY;
        } else {
            struct RTCRayHit rh;
            kdrt_bench_embree_ray(&rh.ray, r, 0);
            rh.hit.geomID = RTC_INVALID_GEOMETRY_ID;
            rh.hit.instID[0] = RTC_INVALID_GEOMETRY_ID;
            rtcIntersect1(c->embree, &ictx, &rh);
            int found = rh.hit.geomID != RTC_INVALID_GEOMETRY_ID;
            hits[i].t = found ? rh.ray.tfar : INFINITY;
            hits[i].prim = found ? rh.hit.primID : KDRT_INVALID_ID;
            hits[i].u = rh.hit.u;
            hits[i].v = rh.hit.v;
        }
    }
#else
    (void)any, (void)s, (void)threads, (void)hits, (void)occ, (void)c;
#endif
}

/* ------------------------------------------------------------------------------------------ */
/* Double-precision brute force                                                                */
/* ------------------------------------------------------------------------------------------ */

/* Moller & Trumbore (1997) in double, edges inclusive; t in (tnear, tfar]. Returns t or -1. */
static double tri_t(const float *pos, const uint32_t *tri, const kdrt_ray *r)
{
    const float *a = &pos[3 * (size_t)tri[0]], *b = &pos[3 * (size_t)tri[1]], *c = &pos[3 * (size_t)tri[2]];
    double e1[3], e2[3], d[3], p[3], tv[3], q[3];
    for (int k = 0; k < 3; k++) {
        e1[k] = (double)b[k] - a[k];
        e2[k] = (double)c[k] - a[k];
        d[k] = r->dir[k];
        tv[k] = (double)r->org[k] - a[k];
    }
    cross3(d, e2, p);
    double det = e1[0] * p[0] + e1[1] * p[1] + e1[2] * p[2];
    if (det == 0.0) return -1;
    double inv = 1.0 / det;
    double u = (tv[0] * p[0] + tv[1] * p[1] + tv[2] * p[2]) * inv;
    if (u < 0.0 || u > 1.0) return -1;
    cross3(tv, e1, q);
    double v = (d[0] * q[0] + d[1] * q[1] + d[2] * q[2]) * inv;
    if (v < 0.0 || u + v > 1.0) return -1;
    double t = (e2[0] * q[0] + e2[1] * q[1] + e2[2] * q[2]) * inv;
    if (!(t > (double)r->tnear) || t > (double)r->tfar) return -1;
    return t;
}

static double brute_closest(const float *pos, const uint32_t *idx, size_t nt, const kdrt_ray *r,
                            size_t *prim)
{
    double best = INFINITY;
    *prim = (size_t)-1;
    for (size_t f = 0; f < nt; f++) {
        double t = tri_t(pos, &idx[3 * f], r);
        if (t >= 0 && t < best) {
            best = t;
            *prim = f;
        }
    }
    return best;
}

static int brute_any(const float *pos, const uint32_t *idx, size_t nt, const kdrt_ray *r)
{
    for (size_t f = 0; f < nt; f++)
        if (tri_t(pos, &idx[3 * f], r) >= 0) return 1;
    return 0;
}

static int rel_close(double a, double b, double tol)
{
    return fabs(a - b) <= tol * fmax(fabs(a), fabs(b));
}

/* Is a closest hit h right, given the true closest t (INFINITY for a miss)? */
static int hit_right(const float *pos, const uint32_t *idx, const kdrt_ray *r, const kdrt_hit *h, double best)
{
    int hit = h->prim != KDRT_INVALID_ID;
    if (!isfinite(best)) return !hit;
    if (!hit) return 0;
    double tp = tri_t(pos, &idx[3 * (size_t)h->prim], r);
    return tp >= 0 && rel_close(tp, best, 1e-5) && rel_close((double)h->t, best, 1e-5);
}

typedef struct verdict {
    size_t disagree, judged, kd_right, embree_right, both_right, neither_right;
} verdict;

/* Judge up to budget / triangles of the disagreeing rays listed in which[0..nd). */
static verdict judge(const kdrt_scene *scene, const ray_set *s, const size_t *which, size_t nd, int any,
                     const kdrt_hit *hk, const kdrt_hit *he, const uint8_t *ok, const uint8_t *oe,
                     double budget, int dump)
{
    verdict v = {nd, 0, 0, 0, 0, 0};
    kdrt_scene_info info;
    kdrt_scene_get_info(scene, &info);
    const float *pos;
    const uint32_t *idx;
    kdrt_scene_get_arrays(scene, &pos, &idx);
    size_t nt = (size_t)info.triangle_count;
    size_t cap = nt ? (size_t)(budget / (double)nt) : nd;
    size_t m = nd < cap ? nd : cap;
    if (m == 0) return v;
    size_t kr = 0, er = 0, br = 0, nr = 0;
#pragma omp parallel for schedule(dynamic, 1) reduction(+ : kr, er, br, nr)
    for (long j = 0; j < (long)m; j++) {
        size_t i = which[(size_t)((double)j * (double)nd / (double)m)];
        const kdrt_ray *r = &s->rays[i];
        int a, b;
        if (any) {
            int truth = brute_any(pos, idx, nt, r);
            a = ok[i] == truth;
            b = oe[i] == truth;
        } else {
            size_t bp;
            double best = brute_closest(pos, idx, nt, r, &bp);
            a = hit_right(pos, idx, r, &hk[i], best);
            b = hit_right(pos, idx, r, &he[i], best);
            if (j < dump) {
                double tk = hk[i].prim != KDRT_INVALID_ID ? tri_t(pos, &idx[3 * (size_t)hk[i].prim], r) : -1;
                double te = he[i].prim != KDRT_INVALID_ID ? tri_t(pos, &idx[3 * (size_t)he[i].prim], r) : -1;
#pragma omp critical
                fprintf(stderr,
                        "  ray %zu org %.9g %.9g %.9g dir %.9g %.9g %.9g: libkdrt prim %d t %.9g (double %.9g)%s, "
                        "Embree prim %d t %.9g (double %.9g)%s, brute force prim %lld t %.9g\n",
                        i, r->org[0], r->org[1], r->org[2], r->dir[0], r->dir[1], r->dir[2], (int)hk[i].prim,
                        (double)hk[i].t, tk, a ? " right" : "", (int)he[i].prim, (double)he[i].t, te,
                        b ? " right" : "", bp == (size_t)-1 ? -1LL : (long long)bp, best);
            }
        }
        kr += a && !b;
        er += b && !a;
        br += a && b;
        nr += !a && !b;
    }
    v.judged = m;
    v.kd_right = kr;
    v.embree_right = er;
    v.both_right = br;
    v.neither_right = nr;
    return v;
}

/* ------------------------------------------------------------------------------------------ */
/* Embree scene and memory                                                                     */
/* ------------------------------------------------------------------------------------------ */

#ifdef KDRT_HAVE_EMBREE
static long long embree_bytes, embree_peak;

static bool memory_monitor(void *user, ssize_t bytes, bool post)
{
    (void)user, (void)post;
    long long cur = __atomic_add_fetch(&embree_bytes, (long long)bytes, __ATOMIC_RELAXED);
    long long peak = __atomic_load_n(&embree_peak, __ATOMIC_RELAXED);
    while (cur > peak && !__atomic_compare_exchange_n(&embree_peak, &peak, cur, true, __ATOMIC_RELAXED,
                                                      __ATOMIC_RELAXED)) {
    }
    return true;
}

static RTCScene embree_scene(RTCDevice dev, const kdrt_scene *scene, double *seconds, long long *held,
                             long long *peak)
{
    long long before = __atomic_load_n(&embree_bytes, __ATOMIC_RELAXED);
    __atomic_store_n(&embree_peak, before, __ATOMIC_RELAXED);
    double t0 = now();
    RTCScene s = kdrt_bench_embree_scene(dev, scene, RTC_SCENE_FLAG_NONE);
    *seconds = now() - t0;
    *held = __atomic_load_n(&embree_bytes, __ATOMIC_RELAXED) - before;
    *peak = __atomic_load_n(&embree_peak, __ATOMIC_RELAXED) - before;
    return s;
}
#endif

/* ------------------------------------------------------------------------------------------ */
/* JSON helpers                                                                                */
/* ------------------------------------------------------------------------------------------ */

static void json_array(const char *key, const double *v, int n, int comma)
{
    printf("\"%s\": [", key);
    for (int i = 0; i < n; i++) printf("%s%.6g", i ? ", " : "", v[i]);
    printf("]%s", comma ? ", " : "");
}

static const char *base_name(const char *path)
{
    const char *s = strrchr(path, '/');
    return s ? s + 1 : path;
}

/* ------------------------------------------------------------------------------------------ */

static int bench_scene(const char *path, const options *o)
{
    static int printed;
    fprintf(stderr, "bench_embree_secondary: %s\n", path);
    kdrt_scene *scene = NULL;
    double t0 = now();
    if (kdrt_scene_load(path, NULL, &scene) != KDRT_OK) {
        fprintf(stderr, "bench_embree_secondary: %s: %s\n", path, kdrt_last_error());
        return 1;
    }
    double load_s = now() - t0;
    kdrt_scene_info info;
    kdrt_scene_get_info(scene, &info);

    /* Builds: all but the last tree are released at once; the scene is kept alive by us. */
    double kd_build[MAX_RUNS], em_build[MAX_RUNS];
    int builds = o->builds < 1 ? 1 : o->builds > MAX_RUNS ? MAX_RUNS : o->builds;
    kdrt_tree *tree = NULL;
    kdrt_build_options bo;
    kdrt_build_options_init(&bo);
    bo.threads = o->threads_max;
    if (o->cost_intersect > 0.0f) bo.cost_intersect = o->cost_intersect;
    for (int b = 0; b < builds; b++) {
        kdrt_tree *t = NULL;
        t0 = now();
        if (kdrt_tree_build(scene, &bo, &t) != KDRT_OK) {
            fprintf(stderr, "bench_embree_secondary: %s: build: %s\n", path, kdrt_last_error());
            kdrt_scene_release(scene);
            return 1;
        }
        kd_build[b] = now() - t0;
        kdrt_tree_release(tree);
        tree = t;
    }
    kdrt_tree_stats st;
    kdrt_tree_get_stats(tree, &st);

    tracers c;
    memset(&c, 0, sizeof c);
    c.tree = tree;
    long long em_held = 0, em_peak = 0;
    int em_version = 0;
#ifdef KDRT_HAVE_EMBREE
    RTCDevice dev = NULL;
    if (o->embree) {
        char cfg[64];
        snprintf(cfg, sizeof cfg, "threads=%d", o->threads_max);
        dev = rtcNewDevice(cfg);
        if (dev) {
            rtcSetDeviceMemoryMonitorFunction(dev, memory_monitor, NULL);
            em_version = (int)rtcGetDeviceProperty(dev, RTC_DEVICE_PROPERTY_VERSION);
            for (int b = 0; b < builds; b++) {
                if (c.have_embree) rtcReleaseScene(c.embree);
                c.embree = embree_scene(dev, scene, &em_build[b], &em_held, &em_peak);
                c.have_embree = 1;
            }
        }
    }
#endif

    ray_set sets[2];
    primary_rays(info.bounds_min, info.bounds_max, o, &sets[0]);
    kdrt_hit *hk = xmalloc(sets[0].n * sizeof *hk), *he = xmalloc(sets[0].n * sizeof *he);
    uint8_t *ok = xmalloc(sets[0].n), *oe = xmalloc(sets[0].n);
    size_t *which = xmalloc(sets[0].n * sizeof *which);
    trace(&c, 0, 0, &sets[0], o->threads_max, hk, NULL);
    bounce_rays(scene, &sets[0], hk, o->seed, &sets[1]);

    if (printed++) printf(",\n");
    printf("{\"scene\": \"%s\", \"path\": \"%s\", \"triangles\": %llu, \"vertices\": %llu, \"load_s\": %.6g, "
           "\"view\": \"%s\", \"size\": %d, \"runs\": %d, \"warmup\": %d, \"threads\": %d, "
           "\"embree\": %s, \"embree_version\": %d, ",
           base_name(path), path, (unsigned long long)info.triangle_count, (unsigned long long)info.vertex_count,
           load_s, o->inside ? "inside" : "outside", o->size, o->runs, o->warmup, o->threads_max,
           c.have_embree ? "true" : "false", em_version);
    printf("\"kdrt_build_threads\": %d, ", o->threads_max);
    json_array("kdrt_build_s", kd_build, builds, 1);
    printf("\"kdrt_bytes\": %llu, \"kdrt_nodes\": %llu, \"kdrt_refs_per_triangle\": %.4f, \"kdrt_sah_cost\": %.4f, "
           "\"kdrt_cost_intersect\": %g, ",
           (unsigned long long)st.bytes, (unsigned long long)st.node_count,
           (double)st.triangle_refs / (double)(info.triangle_count ? info.triangle_count : 1), st.sah_cost,
           (double)bo.cost_intersect);
    if (c.have_embree) {
        json_array("embree_build_s", em_build, builds, 1);
        long long buffers = (long long)(12 * info.vertex_count + 12 * info.triangle_count);
        printf("\"embree_bytes_total\": %lld, \"embree_bytes_buffers\": %lld, \"embree_bytes\": %lld, "
               "\"embree_peak_build_bytes\": %lld, ",
               em_held, buffers, em_held - buffers, em_peak);
    }
    printf("\"sets\": [");

    static const char *set_names[2] = {"primary", "secondary"};
    for (int si = 0; si < 2; si++) {
        const ray_set *s = &sets[si];
        fprintf(stderr, "  %s rays: %zu\n", set_names[si], s->n);
        printf("%s{\"rays\": \"%s\", \"count\": %zu, \"queries\": [", si ? ", " : "", set_names[si], s->n);
        for (int any = 0; any < 2; any++) {
            printf("%s{\"query\": \"%s\", \"threads\": [", any ? ", " : "", any ? "any" : "closest");
            for (int th = 1; th <= o->threads_max; th++) {
                double tk[MAX_RUNS], te[MAX_RUNS];
                for (int w = 0; w < o->warmup; w++) {
                    trace(&c, 0, any, s, th, hk, ok);
                    if (c.have_embree) trace(&c, 1, any, s, th, he, oe);
                }
                for (int r = 0; r < o->runs; r++)
                    for (int k = 0; k < 2; k++) {
                        int which_tracer = (r & 1) ? 1 - k : k;
                        if (which_tracer == 1 && !c.have_embree) continue;
                        double t1 = now();
                        trace(&c, which_tracer, any, s, th, which_tracer ? he : hk, which_tracer ? oe : ok);
                        (which_tracer ? te : tk)[r] = now() - t1;
                    }
                printf("%s{\"threads\": %d, ", th > 1 ? ", " : "", th);
                json_array("kdrt_s", tk, o->runs, c.have_embree);
                if (c.have_embree) json_array("embree_s", te, o->runs, 0);
                printf("}");
            }
            printf("]");
            /* Agreement, from the last runs' results (identical for every thread count). */
            if (c.have_embree) {
                size_t same_hit = 0, same_prim = 0, same_t = 0, nd = 0, kd_hits = 0, em_hits = 0;
                for (size_t i = 0; i < s->n; i++) {
                    int agree;
                    if (any) {
                        agree = ok[i] == oe[i];
                        same_hit += agree;
                        kd_hits += ok[i];
                        em_hits += oe[i];
                    } else {
                        int a = hk[i].prim != KDRT_INVALID_ID, b = he[i].prim != KDRT_INVALID_ID;
                        kd_hits += a;
                        em_hits += b;
                        int sp = a && b && hk[i].prim == he[i].prim;
                        int stt = a && b && rel_close((double)hk[i].t, (double)he[i].t, 1e-5);
                        same_hit += a == b;
                        same_prim += sp;
                        same_t += stt;
                        agree = a == b && (!a || (sp && stt));
                    }
                    if (!agree) which[nd++] = i;
                }
                verdict v = o->brute > 0 ? judge(scene, s, which, nd, any, hk, he, ok, oe, o->brute, o->dump)
                                         : (verdict){nd, 0, 0, 0, 0, 0};
                printf(", \"kdrt_hits\": %zu, \"embree_hits\": %zu, \"same_hit\": %zu", kd_hits, em_hits, same_hit);
                if (!any) printf(", \"same_prim\": %zu, \"same_t\": %zu", same_prim, same_t);
                printf(", \"disagree\": %zu, \"judged\": %zu, \"kdrt_right\": %zu, \"embree_right\": %zu, "
                       "\"both_right\": %zu, \"neither_right\": %zu",
                       v.disagree, v.judged, v.kd_right, v.embree_right, v.both_right, v.neither_right);
            }
            printf("}");
        }
        printf("]}");
        fflush(stdout);
    }
    printf("]}");
    fflush(stdout);

    free(hk);
    free(he);
    free(ok);
    free(oe);
    free(which);
    free(sets[0].rays);
    free(sets[1].rays);
#ifdef KDRT_HAVE_EMBREE
    if (c.have_embree) rtcReleaseScene(c.embree);
    if (dev) rtcReleaseDevice(dev);
#endif
    kdrt_tree_release(tree);
    kdrt_scene_release(scene);
    return 0;
}

static void usage(void)
{
    fprintf(stderr, "usage: bench_embree_secondary [--size N] [--runs N] [--warmup N] [--builds N] "
                    "[--threads-max P] [--view outside|inside] [--zoom F] [--cost-intersect C] [--brute N] [--seed S] [--dump N] "
                    "[--no-embree] SCENE.obj ...\n");
}

int main(int argc, char **argv)
{
    options o = {512, 5, 1, 3, 2, 0, 1, 0, 0.5f, 0.0f, 1e9, 1};
    const char *files[256];
    int nfiles = 0, status = 0;
    for (int i = 1; i < argc; i++) {
        const char *a = argv[i];
        int more = i + 1 < argc;
        if (!strcmp(a, "--size") && more) o.size = atoi(argv[++i]);
        else if (!strcmp(a, "--runs") && more) o.runs = atoi(argv[++i]);
        else if (!strcmp(a, "--warmup") && more) o.warmup = atoi(argv[++i]);
        else if (!strcmp(a, "--builds") && more) o.builds = atoi(argv[++i]);
        else if (!strcmp(a, "--threads-max") && more) o.threads_max = atoi(argv[++i]);
        else if (!strcmp(a, "--view") && more) o.inside = !strcmp(argv[++i], "inside");
        else if (!strcmp(a, "--zoom") && more) o.zoom = (float)atof(argv[++i]);
        else if (!strcmp(a, "--cost-intersect") && more) o.cost_intersect = (float)atof(argv[++i]);
        else if (!strcmp(a, "--brute") && more) o.brute = atof(argv[++i]);
        else if (!strcmp(a, "--seed") && more) o.seed = strtoull(argv[++i], NULL, 10);
        else if (!strcmp(a, "--dump") && more) o.dump = atoi(argv[++i]);
        else if (!strcmp(a, "--no-embree")) o.embree = 0;
        else if (!strcmp(a, "--help") || !strcmp(a, "-h")) {
            usage();
            return 0;
        } else if (a[0] == '-') {
            usage();
            return 2;
        } else if (nfiles < 256) files[nfiles++] = a;
    }
    if (nfiles == 0 || o.size < 1 || o.runs < 1 || o.runs > MAX_RUNS || o.warmup < 0 || o.threads_max < 1 ||
        o.threads_max > MAX_THREADS) {
        usage();
        return 2;
    }
#ifndef KDRT_HAVE_EMBREE
    if (o.embree) fprintf(stderr, "bench_embree_secondary: built without Embree 3: libkdrt only\n");
#endif
    printf("[");
    for (int i = 0; i < nfiles; i++) status |= bench_scene(files[i], &o);
    printf("]\n");
    return status;
}
