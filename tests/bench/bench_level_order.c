/* bench_level_order.c - what the progressive job's level order costs a ray tracer by itself.
 *
 *     bench_level_order [--json] [--reps N] [--warmup N] SCENE.obj[.gz] ...   (N: 41 and 2)
 *
 * The 512 x 512 primary rays (closest hit, no shading) of bench_progressive's view, and then the
 * shadow rays of their hits (any hit, towards kdrt_render()'s headlight; see make_shadows), one
 * thread, traced in two orders that hold the same rays:
 *   D  dense, kdrt_render()'s order at its default tile size: 16 x 16 pixel tiles row-major, in
 *      a tile its 4 x 4 blocks (one packet each) row-major, in a block its 2 x 2 quads row-major
 *      (lanes TL TR BL BR);
 *   L  level order, as a kdrt_job frame traces them (lib/render/progressive.c: kdrt__prog_plan,
 *      item_pixels): levels 32, 16, 8, 4, 2, 1 one after the other, the grid of level s being the
 *      multiples of s and the last row and column (511), level s its points off the 2s-grid; in
 *      a level, items of 4 grid rows x 16 grid columns in tiles of 16 x 16 grid points, in an item
 *      its new points quad column by quad column, cut into runs of 16 (one packet each; an item's
 *      last run may be shorter, its other lanes masked off).
 * Shadow rays keep their primary rays' packets, lanes without one masked off.
 * Tracers: K16 kdrt__intersect16, the renderer's 16-ray packets; K4 the public
 * kdrt_tree_intersect_batch (threads 1; consecutive rays four at a time), one call per level in
 * L, one for all in D; K1 kdrt_tree_intersect, one ray at a time; and with Embree 3 (built with
 * -DKDRT_HAVE_EMBREE, as meson does when it finds libembree3): E1 rtcIntersect1 and E16
 * rtcIntersect16 on the same packets, device "threads=1", RTC_BUILD_QUALITY_HIGH. Shadow rays:
 * K16 kdrt__occluded16, K1 kdrt_tree_occluded, E1 rtcOccluded1, E16 rtcOccluded16.
 * Timed: each whole pass (rays precomputed, results stored in sequence order), REPS times after
 * WARMUP untimed ones, D and L alternating which goes first; the minimum and the median per ray
 * are printed with L / D. Checked: every pixel is in L once; every tracer gives every ray the same
 * hit in both orders (triangle and t, bit for bit: "same_hits" in the JSON); K16 and K4 give the
 * same triangles as K1 ("same_triangles_as_k1"; Embree's are its own); every shadow tracer gives
 * every shadow ray the same answer in both orders, and K16 the answers of K1 ("same_as_k1",
 * reported for Embree's too). A failed check makes the
 * exit status 1 in text mode; with --json it is in the output (BENCHMARKS.md shows it) and the
 * status is 0 unless a scene could not be run.
 *
 * Why: bench_progressive shows a job frame costing 1.2 - 1.3 x the one-shot render on bunny and
 * dragon-1600k. This separates the share that the ray order itself costs, and shows whether a
 * production tracer pays it too (docs/progressive-cost.md, "Session 10").
 */
#define _POSIX_C_SOURCE 200809L
#include "kdrt.h"
#include "kdtree/traverse.h"
#include "bench_common.h"


#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#define W 512
#define H 512
#define N (W * H)

static double now(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

typedef struct order {
    const char *name;
    uint32_t n;
    uint32_t *pix;       /* pixel index y*W+x of each ray in sequence */
    kdrt_ray *rays;      /* AoS */
    float *org, *dir, *tnear, *tfar; /* SoA for batch */
    uint32_t npk;        /* packets: [pk_start[i], pk_start[i]+pk_n[i]) */
    uint32_t *pk_start, *pk_n;
    uint32_t ncall;      /* batch calls (KB): [call_start[i], +call_n[i]) */
    uint32_t call_start[8], call_n[8];
} order;

static void *xmalloc(size_t n)
{
    void *p = malloc(n);
    if (!p) { fprintf(stderr, "oom\n"); exit(1); }
    return p;
}

static void order_alloc(order *o, const char *name)
{
    o->name = name;
    o->n = 0;
    o->pix = xmalloc(N * sizeof(uint32_t));
    o->rays = xmalloc(N * sizeof(kdrt_ray));
    o->org = xmalloc(3 * N * sizeof(float));
    o->dir = xmalloc(3 * N * sizeof(float));
    o->tnear = xmalloc(N * sizeof(float));
    o->tfar = xmalloc(N * sizeof(float));
    o->pk_start = xmalloc(N * sizeof(uint32_t));
    o->pk_n = xmalloc(N * sizeof(uint32_t));
    o->npk = 0;
    o->ncall = 0;
}

static void order_free(order *o)
{
    free(o->pix);
    free(o->rays);
    free(o->org);
    free(o->dir);
    free(o->tnear);
    free(o->tfar);
    free(o->pk_start);
    free(o->pk_n);
}

static void push(order *o, uint32_t x, uint32_t y) { o->pix[o->n++] = y * W + x; }

static void packet_begin(order *o) { o->pk_start[o->npk] = o->n; o->pk_n[o->npk] = 0; }
static void packet_end(order *o)
{
    o->pk_n[o->npk] = o->n - o->pk_start[o->npk];
    if (o->pk_n[o->npk]) o->npk++;
}

/* D: kdrt_render()'s order with its default tile size: 16 x 16 pixel tiles row-major, in a tile
 * its 4 x 4 blocks row-major, in a block its 2 x 2 quads row-major (lanes TL TR BL BR). */
static void make_dense(order *o)
{
    order_alloc(o, "D");
    o->call_start[0] = 0;
    for (uint32_t ty = 0; ty < H; ty += 16)
        for (uint32_t tx = 0; tx < W; tx += 16)
            for (uint32_t by = ty; by < ty + 16; by += 4)
                for (uint32_t bx = tx; bx < tx + 16; bx += 4) {
                    packet_begin(o);
                    for (uint32_t qy = 0; qy < 4; qy += 2)
                        for (uint32_t qx = 0; qx < 4; qx += 2) {
                            push(o, bx + qx, by + qy);
                            push(o, bx + qx + 1, by + qy);
                            push(o, bx + qx, by + qy + 1);
                            push(o, bx + qx + 1, by + qy + 1);
                        }
                    packet_end(o);
                }
    o->call_n[0] = o->n;
    o->ncall = 1;
}

/* The job's grid along an axis of n pixels at spacing s: the multiples of s and n - 1. */
static uint32_t grid_list(uint32_t n, uint32_t s, uint32_t *out)
{
    uint32_t k = 0;
    for (uint32_t v = 0; v < n; v += s) out[k++] = v;
    if ((n - 1) % s != 0) out[k++] = n - 1;
    return k;
}

static int on_grid(uint32_t v, uint32_t n, uint32_t s) { return v % s == 0 || v == n - 1; }

/* L: a job frame's order (lib/render/progressive.c: kdrt__prog_plan, item_pixels). */
static void make_levels(order *o)
{
    order_alloc(o, "L");
    uint32_t gx[W + 1], gy[H + 1];
    for (uint32_t s = 32; s >= 1; s /= 2) {
        const int first = s == 32;
        const uint32_t gw = grid_list(W, s, gx), gh = grid_list(H, s, gy);
        o->call_start[o->ncall] = o->n;
        for (uint32_t band = 0; band < gh; band += 16)
            for (uint32_t ca = 0; ca < gw; ca += 16)
                for (uint32_t r0 = band; r0 < gh && r0 < band + 16; r0 += 4) {
                    /* one item: grid rows r0 .. r0 + 3, grid columns ca .. ca + 15 (those that
                     * exist); its new points quad column by quad column, in each the quad of
                     * rows 0-1 then of rows 2-3, lanes TL TR BL BR; runs of 16 are packets */
                    const uint32_t cb = gw - ca < 16 ? gw : ca + 16;
                    uint32_t seq[64], g = 0;
                    for (uint32_t qc = ca; qc < cb; qc += 2)
                        for (uint32_t dj = 0; dj < 4; dj++)
                            for (uint32_t c = 0; c < 2; c++) {
                                if (r0 + dj >= gh || qc + c >= cb) continue;
                                const uint32_t x = gx[qc + c], y = gy[r0 + dj];
                                /* traced at a coarser level: both coordinates on the 2s grid */
                                if (!first && on_grid(x, W, 2 * s) && on_grid(y, H, 2 * s)) continue;
                                seq[g++] = y * W + x;
                            }
                    for (uint32_t i = 0; i < g; i += 16) {
                        packet_begin(o);
                        for (uint32_t k = i; k < g && k < i + 16; k++) o->pix[o->n++] = seq[k];
                        packet_end(o);
                    }
                }
        o->call_n[o->ncall] = o->n - o->call_start[o->ncall];
        o->ncall++;
        if (s == 1) break;
    }
}

static void fill_rays(order *o, const kdrt_camera *cam)
{
    for (uint32_t i = 0; i < o->n; i++) {
        uint32_t x = o->pix[i] % W, y = o->pix[i] / W;
        kdrt_ray r;
        if (kdrt_camera_ray(cam, (float)x + 0.5f, (float)y + 0.5f, &r) != KDRT_OK) exit(2);
        o->rays[i] = r;
        for (int a = 0; a < 3; a++) {
            o->org[3 * i + a] = r.org[a];
            o->dir[3 * i + a] = r.dir[a];
        }
        o->tnear[i] = r.tnear;
        o->tfar[i] = r.tfar;
    }
}

/* results in sequence order */
typedef struct res { float *t; uint32_t *prim; float *u, *v; } res;

static void res_alloc(res *r)
{
    r->t = xmalloc(N * sizeof(float));
    r->prim = xmalloc(N * sizeof(uint32_t));
    r->u = xmalloc(N * sizeof(float));
    r->v = xmalloc(N * sizeof(float));
}

/* The tracers; the Embree ones only when built with it. */
static void res_free(res *r)
{
    free(r->t);
    free(r->prim);
    free(r->u);
    free(r->v);
}

enum { T_K16, T_K4, T_K1,
#ifdef KDRT_HAVE_EMBREE
       T_E1, T_E16,
#endif
       T_COUNT };
static const char *tname[T_COUNT] = {"K16 kdrt__intersect16", "K4 kdrt_tree_intersect_batch", "K1 kdrt_tree_intersect",
#ifdef KDRT_HAVE_EMBREE
                                     "E1 rtcIntersect1", "E16 rtcIntersect16",
#endif
};

#ifdef KDRT_HAVE_EMBREE
typedef RTCScene embree_scene;
#else
typedef void *embree_scene;
#endif

static void trace(int t, const order *o, embree_scene es, const kdrt_tree *tree, res *r)
{
    (void)es;
    switch (t) {
    case T_K16: {
        for (uint32_t p = 0; p < o->npk; p++) {
            const uint32_t s0 = o->pk_start[p], m = o->pk_n[p];
            kdrt_ray rays[16];
            kdrt_hit hits[16];
            for (uint32_t k = 0; k < 16; k++) rays[k] = o->rays[s0 + (k < m ? k : 0)];
            kdrt__intersect16(tree, rays, (int)((1u << m) - 1u), hits);
            for (uint32_t k = 0; k < m; k++) {
                r->t[s0 + k] = hits[k].t, r->prim[s0 + k] = hits[k].prim;
                r->u[s0 + k] = hits[k].u, r->v[s0 + k] = hits[k].v;
            }
        }
        break;
    }
    case T_K4: {
        for (uint32_t c = 0; c < o->ncall; c++) {
            const uint32_t s0 = o->call_start[c], m = o->call_n[c];
            kdrt_ray_batch b;
            b.count = m;
            b.org = o->org + 3 * (size_t)s0;
            b.dir = o->dir + 3 * (size_t)s0;
            b.tnear = o->tnear + s0;
            b.tfar = o->tfar + s0;
            b.tnear_all = 0.0f;
            b.tfar_all = INFINITY;
            if (kdrt_tree_intersect_batch(tree, &b, r->t + s0, r->prim + s0, r->u + s0, r->v + s0, 1) != KDRT_OK) {
                fprintf(stderr, "batch failed: %s\n", kdrt_last_error());
                exit(3);
            }
        }
        break;
    }
    case T_K1: {
        for (uint32_t i = 0; i < o->n; i++) {
            kdrt_hit h;
            kdrt_tree_intersect(tree, &o->rays[i], &h);
            r->t[i] = h.t, r->prim[i] = h.prim, r->u[i] = h.u, r->v[i] = h.v;
        }
        break;
    }
#ifdef KDRT_HAVE_EMBREE
    case T_E1: {
        struct RTCIntersectContext ictx;
        rtcInitIntersectContext(&ictx);
        for (uint32_t i = 0; i < o->n; i++) {
            const kdrt_ray *q = &o->rays[i];
            struct RTCRayHit rh;
            kdrt_bench_embree_ray(&rh.ray, q, 0);
            rh.hit.geomID = RTC_INVALID_GEOMETRY_ID;
            rh.hit.instID[0] = RTC_INVALID_GEOMETRY_ID;
            rtcIntersect1(es, &ictx, &rh);
            int found = rh.hit.geomID != RTC_INVALID_GEOMETRY_ID;
            r->t[i] = found ? rh.ray.tfar : INFINITY;
            r->prim[i] = found ? rh.hit.primID : KDRT_INVALID_ID;
            r->u[i] = found ? rh.hit.u : 0.0f;
            r->v[i] = found ? rh.hit.v : 0.0f;
        }
        break;
    }
    case T_E16: {
        struct RTCIntersectContext ictx;
        rtcInitIntersectContext(&ictx);
        struct RTCRayHit16 rh __attribute__((aligned(64)));
        int valid[16] __attribute__((aligned(64)));
        for (uint32_t p = 0; p < o->npk; p++) {
            const uint32_t s0 = o->pk_start[p], m = o->pk_n[p];
            for (uint32_t k = 0; k < 16; k++) {
                const kdrt_ray *q = &o->rays[s0 + (k < m ? k : 0)];
                valid[k] = k < m ? -1 : 0;
                kdrt_bench_embree_ray16(&rh.ray, (int)k, q);
                rh.hit.geomID[k] = RTC_INVALID_GEOMETRY_ID;
                rh.hit.instID[0][k] = RTC_INVALID_GEOMETRY_ID;
            }
            rtcIntersect16(valid, es, &ictx, &rh);
            for (uint32_t k = 0; k < m; k++) {
                int found = rh.hit.geomID[k] != RTC_INVALID_GEOMETRY_ID;
                r->t[s0 + k] = found ? rh.ray.tfar[k] : INFINITY;
                r->prim[s0 + k] = found ? rh.hit.primID[k] : KDRT_INVALID_ID;
                r->u[s0 + k] = found ? rh.hit.u[k] : 0.0f;
                r->v[s0 + k] = found ? rh.hit.v[k] : 0.0f;
            }
        }
        break;
    }
#endif
    }
}

/* Shadow rays: from each primary hit (K1's, dense order) towards the headlight kdrt_render()
 * puts in a scene without lights (at the eye, raised by a quarter of the viewing distance along
 * the camera's up), offset from the surface and cut just short of the light as the renderer
 * does (lib/render/shade.c), only where the hit faces both the eye and the light. In each
 * order they keep their primary rays' packets, the lanes without a shadow ray masked off, as
 * the renderer traces a packet's shadow rays. */
typedef struct shadows {
    kdrt_ray *ray;    /* per pixel */
    uint8_t *has;     /* per pixel: 1 when the pixel has a shadow ray */
    uint32_t n;
} shadows;

enum { S_K16, S_K1,
#ifdef KDRT_HAVE_EMBREE
       S_E1, S_E16,
#endif
       S_COUNT };
static const char *sname[S_COUNT] = {"K16 kdrt__occluded16", "K1 kdrt_tree_occluded",
#ifdef KDRT_HAVE_EMBREE
                                     "E1 rtcOccluded1", "E16 rtcOccluded16",
#endif
};

static void make_shadows(shadows *sh, const kdrt_scene *scene, const kdrt_camera *cam, const order *dense,
                         const res *k1)
{
    const float *pos;
    const uint32_t *idx;
    kdrt_scene_get_arrays(scene, &pos, &idx);
    float eye[3], at[3], up[3], f[3], u[3], light[3];
    kdrt_camera_get_view(cam, eye, at, up);
    float dist = 0.0f, fu = 0.0f, un = 0.0f;
    for (int a = 0; a < 3; a++) dist += (at[a] - eye[a]) * (at[a] - eye[a]);
    dist = sqrtf(dist);
    for (int a = 0; a < 3; a++) f[a] = (at[a] - eye[a]) / dist;
    for (int a = 0; a < 3; a++) fu += up[a] * f[a];
    for (int a = 0; a < 3; a++) u[a] = up[a] - fu * f[a];
    for (int a = 0; a < 3; a++) un += u[a] * u[a];
    for (int a = 0; a < 3; a++) light[a] = eye[a] + 0.25f * dist * u[a] / sqrtf(un);
    sh->ray = xmalloc(N * sizeof(kdrt_ray));
    memset(sh->ray, 0, N * sizeof(kdrt_ray));   /* pixels without one: masked lanes */
    sh->has = xmalloc(N);
    memset(sh->has, 0, N);
    sh->n = 0;
    for (uint32_t i = 0; i < N; i++) {
        const uint32_t prim = k1->prim[i], px = dense->pix[i];
        if (prim == KDRT_INVALID_ID) continue;
        const kdrt_ray *q = &dense->rays[i];
        const float *v0 = pos + 3 * idx[3 * prim], *v1 = pos + 3 * idx[3 * prim + 1], *v2 = pos + 3 * idx[3 * prim + 2];
        float e1[3], e2[3], ng[3], p[3], l[3], nn = 0.0f, nd = 0.0f, nl = 0.0f, mag = 0.0f;
        for (int a = 0; a < 3; a++) {
            e1[a] = v1[a] - v0[a];
            e2[a] = v2[a] - v0[a];
            p[a] = q->org[a] + k1->t[i] * q->dir[a];
        }
        ng[0] = e1[1] * e2[2] - e1[2] * e2[1];
        ng[1] = e1[2] * e2[0] - e1[0] * e2[2];
        ng[2] = e1[0] * e2[1] - e1[1] * e2[0];
        for (int a = 0; a < 3; a++) nn += ng[a] * ng[a], nd += ng[a] * q->dir[a];
        if (!(nn > 0.0f)) continue;
        const float sgn = nd > 0.0f ? -1.0f : 1.0f;   /* the normal facing the eye */
        for (int a = 0; a < 3; a++) {
            ng[a] *= sgn / sqrtf(nn);
            nl += ng[a] * (light[a] - p[a]);
            mag = fmaxf(mag, fabsf(p[a]));
        }
        if (!(nl > 0.0f)) continue;   /* the light is behind the surface: no shadow ray */
        const float eps = fmaxf(mag * 0x1p-18f, 0x1p-100f);
        kdrt_ray *r = &sh->ray[px];
        for (int a = 0; a < 3; a++) {
            r->org[a] = p[a] + eps * ng[a];
            l[a] = light[a] - r->org[a];
            r->dir[a] = l[a];
        }
        r->tnear = 0.0f;
        r->tfar = 1.0f - 1e-4f;
        sh->has[px] = 1;
        sh->n++;
    }
}

/* The shadow rays of order o with tracer t: occ[pixel] = 1 when occluded. */
static void trace_shadows(int t, const order *o, const shadows *sh, embree_scene es, const kdrt_tree *tree,
                          uint8_t *occ)
{
    (void)es;
    switch (t) {
    case S_K16:
        for (uint32_t p = 0; p < o->npk; p++) {
            const uint32_t s0 = o->pk_start[p], m = o->pk_n[p];
            kdrt_ray rays[16];
            int lanes = 0;
            for (uint32_t k = 0; k < 16; k++) {
                const uint32_t px = o->pix[s0 + (k < m ? k : 0)];
                rays[k] = sh->ray[px];
                if (k < m && sh->has[px]) lanes |= 1 << k;
            }
            if (!lanes) continue;
            const int hit = kdrt__occluded16(tree, rays, lanes);
            for (uint32_t k = 0; k < m; k++)
                if ((lanes >> k) & 1) occ[o->pix[s0 + k]] = (uint8_t)((hit >> k) & 1);
        }
        break;
    case S_K1:
        for (uint32_t i = 0; i < o->n; i++) {
            const uint32_t px = o->pix[i];
            if (!sh->has[px]) continue;
            int32_t h = 0;
            kdrt_tree_occluded(tree, &sh->ray[px], &h);
            occ[px] = (uint8_t)(h != 0);
        }
        break;
#ifdef KDRT_HAVE_EMBREE
    case S_E1: {
        struct RTCIntersectContext ictx;
        rtcInitIntersectContext(&ictx);
        for (uint32_t i = 0; i < o->n; i++) {
            const uint32_t px = o->pix[i];
            if (!sh->has[px]) continue;
            const kdrt_ray *q = &sh->ray[px];
            struct RTCRay ry;
            kdrt_bench_embree_ray(&ry, q, 0);
            rtcOccluded1(es, &ictx, &ry);
            occ[px] = (uint8_t)(ry.tfar < 0.0f);
        }
        break;
    }
    case S_E16: {
        struct RTCIntersectContext ictx;
        rtcInitIntersectContext(&ictx);
        struct RTCRay16 ry __attribute__((aligned(64)));
        int valid[16] __attribute__((aligned(64)));
        for (uint32_t p = 0; p < o->npk; p++) {
            const uint32_t s0 = o->pk_start[p], m = o->pk_n[p];
            int any = 0;
            for (uint32_t k = 0; k < 16; k++) {
                const uint32_t px = o->pix[s0 + (k < m ? k : 0)];
                const kdrt_ray *q = &sh->ray[px];
                valid[k] = k < m && sh->has[px] ? -1 : 0;
                any |= valid[k];
                kdrt_bench_embree_ray16(&ry, (int)k, q);
            }
            if (!any) continue;
            rtcOccluded16(valid, es, &ictx, &ry);
            for (uint32_t k = 0; k < m; k++)
                if (valid[k]) occ[o->pix[s0 + k]] = (uint8_t)(ry.tfar[k] < 0.0f);
        }
        break;
    }
#endif
    }
}

static void loadavg(char *buf, size_t n)
{
    FILE *f = fopen("/proc/loadavg", "r");
    buf[0] = 0;
    if (f) {
        if (!fgets(buf, (int)n, f)) buf[0] = 0;
        fclose(f);
    }
    size_t l = strlen(buf);
    if (l && buf[l - 1] == '\n') buf[l - 1] = 0;
}

static int cmpd(const void *a, const void *b)
{
    double x = *(const double *)a, y = *(const double *)b;
    return x < y ? -1 : x > y;
}

/* One scene: the text report on txt; with json, its JSON object on stdout (after a comma unless
 * first). Returns nonzero on failure or when hits differ. */
/* A JSON string: quotes, backslashes and control characters escaped. */
static void json_string(const char *v)
{
    putchar('"');
    for (const unsigned char *c = (const unsigned char *)v; *c; c++) {
        if (*c == '"' || *c == '\\') printf("\\%c", *c);
        else if (*c < 0x20) printf("\\u%04x", *c);
        else putchar(*c);
    }
    putchar('"');
}

/* One scene: the text report on txt; with json, its JSON object on stdout (after a comma unless
 * first). Returns -1 when the scene could not be run (nothing printed on stdout), else 1 when a
 * check failed and 0 when all passed. */
static int run_scene(const char *path, int reps, int warm, int json, int first)
{
    FILE *txt = json ? stderr : stdout;
    char la[128], la0[128];
    loadavg(la, sizeof la);
    fprintf(txt, "scene %s\nloadavg before: %s\n", path, la);
    memcpy(la0, la, sizeof la);

    kdrt_scene *scene = NULL;
    if (kdrt_scene_load(path, NULL, &scene) != KDRT_OK) { fprintf(stderr, "%s\n", kdrt_last_error()); return -1; }
    kdrt_build_options bo;
    kdrt_build_options_init(&bo);
    kdrt_tree *tree = NULL;
    double t0 = now();
    if (kdrt_tree_build(scene, &bo, &tree) != KDRT_OK) { fprintf(stderr, "%s\n", kdrt_last_error()); return -1; }
    double tb = now() - t0;
    kdrt_scene_info si;
    kdrt_scene_get_info(scene, &si);
    fprintf(txt, "triangles %llu, kdrt build %.2f s\n", (unsigned long long)si.triangle_count, tb);

    kdrt_camera *cam = kdrt_bench_fit_camera(tree, W, H);   /* bench_progressive's view */
    if (!cam) return -1;

#ifdef KDRT_HAVE_EMBREE
    RTCDevice dev = rtcNewDevice("threads=1");
    if (!dev) { fprintf(stderr, "rtcNewDevice failed\n"); return -1; }
    fprintf(txt, "embree version %ld, native ray16 %ld, ray8 %ld, ray4 %ld, backface culling %ld\n",
           (long)rtcGetDeviceProperty(dev, RTC_DEVICE_PROPERTY_VERSION),
           (long)rtcGetDeviceProperty(dev, RTC_DEVICE_PROPERTY_NATIVE_RAY16_SUPPORTED),
           (long)rtcGetDeviceProperty(dev, RTC_DEVICE_PROPERTY_NATIVE_RAY8_SUPPORTED),
           (long)rtcGetDeviceProperty(dev, RTC_DEVICE_PROPERTY_NATIVE_RAY4_SUPPORTED),
           (long)rtcGetDeviceProperty(dev, RTC_DEVICE_PROPERTY_BACKFACE_CULLING_ENABLED));
    t0 = now();
    RTCScene es = kdrt_bench_embree_scene(dev, scene, RTC_SCENE_FLAG_NONE);
    fprintf(txt, "embree build %.2f s\n", now() - t0);
#else
    embree_scene es = NULL;
    fprintf(txt, "built without Embree: libkdrt tracers only\n");
#endif

    order ord[2];
    make_dense(&ord[0]);
    make_levels(&ord[1]);
    for (int k = 0; k < 2; k++) {
        if (ord[k].n != N) { fprintf(stderr, "order %s has %u rays\n", ord[k].name, ord[k].n); return -1; }
        fill_rays(&ord[k], cam);
    }
    /* each pixel exactly once in L */
    {
        uint8_t *seen = xmalloc(N);
        memset(seen, 0, N);
        for (uint32_t i = 0; i < N; i++) seen[ord[1].pix[i]]++;
        for (uint32_t i = 0; i < N; i++)
            if (seen[i] != 1) { fprintf(stderr, "pixel %u seen %u times\n", i, seen[i]); return -1; }
        free(seen);
        uint32_t hist[17] = {0};
        for (uint32_t p = 0; p < ord[1].npk; p++) hist[ord[1].pk_n[p]]++;
        fprintf(txt, "packets D %u (all 16), L %u:", ord[0].npk, ord[1].npk);
        for (int k = 0; k <= 16; k++) if (hist[k]) fprintf(txt, " %u x %d", hist[k], k);
        fprintf(txt, "\nL levels:");
        for (uint32_t c2 = 0; c2 < ord[1].ncall; c2++) fprintf(txt, " %u", ord[1].call_n[c2]);
        fprintf(txt, "\n");
    }

    res r[T_COUNT][2];
    for (int t = 0; t < T_COUNT; t++)
        for (int k = 0; k < 2; k++) res_alloc(&r[t][k]);
    static double tm[T_COUNT][2][200];
    for (int rep = -warm; rep < reps; rep++)
        for (int t = 0; t < T_COUNT; t++)
            for (int j = 0; j < 2; j++) {
                int k = ((rep + t) & 1) ? 1 - j : j; /* alternate which order goes first */
                double a = now();
                trace(t, &ord[k], es, tree, &r[t][k]);
                double b = now();
                if (rep >= 0) tm[t][k][rep] = b - a;
            }
    loadavg(la, sizeof la);

    /* scatter to pixels for agreement */
    static uint32_t prim_px[T_COUNT][2][N];
    static float t_px[T_COUNT][2][N];
    uint32_t miss[T_COUNT] = {0};
    int bad = 0, same[T_COUNT];
    double stat[T_COUNT][2][2];   /* [tracer][D, L][min, median] ns per ray */
    for (int t = 0; t < T_COUNT; t++)
        for (int k = 0; k < 2; k++)
            for (uint32_t i = 0; i < N; i++) {
                prim_px[t][k][ord[k].pix[i]] = r[t][k].prim[i];
                t_px[t][k][ord[k].pix[i]] = r[t][k].t[i];
                if (k == 0 && r[t][k].prim[i] == KDRT_INVALID_ID) miss[t]++;
            }

    fprintf(txt, "\n%-28s %9s %9s %7s | %9s %9s %7s | %s\n", "tracer", "D min", "L min", "L/D", "D med",
           "L med", "L/D", "D-vs-L agreement (prim, t bitwise); misses");
    for (int t = 0; t < T_COUNT; t++) {
        double mn[2], md[2];
        for (int k = 0; k < 2; k++) {
            double s[200];
            memcpy(s, tm[t][k], reps * sizeof(double));
            qsort(s, reps, sizeof(double), cmpd);
            mn[k] = s[0] * 1e9 / N;
            md[k] = (reps % 2 ? s[reps / 2] : 0.5 * (s[reps / 2 - 1] + s[reps / 2])) * 1e9 / N;
        }
        uint32_t ap = 0, at = 0;
        for (uint32_t i = 0; i < N; i++) {
            ap += prim_px[t][0][i] == prim_px[t][1][i];
            at += memcmp(&t_px[t][0][i], &t_px[t][1][i], sizeof(float)) == 0;
        }
        same[t] = ap == N && at == N;
        if (!same[t]) bad = 1;
        for (int k = 0; k < 2; k++) {
            stat[t][k][0] = mn[k];
            stat[t][k][1] = md[k];
        }
        fprintf(txt, "%-28s %9.1f %9.1f %7.3f | %9.1f %9.1f %7.3f | prim %.4f%% t %.4f%%; misses %u\n", tname[t], mn[0],
               mn[1], mn[1] / mn[0], md[0], md[1], md[1] / md[0], 100.0 * ap / N, 100.0 * at / N, miss[t]);
    }
    /* cross-tracer (D order): libkdrt's three must agree exactly; Embree's hits are its own */
    fprintf(txt, "\nsame triangle as K1 (D order):");
    int same_k1[T_COUNT];
    for (int t = 0; t < T_COUNT; t++) {
        uint32_t a = 0;
        for (uint32_t i = 0; i < N; i++) a += prim_px[t][0][i] == prim_px[T_K1][0][i];
        same_k1[t] = a == N;
        if (t == T_K1) continue;
        fprintf(txt, " %s %.4f%%", tname[t], 100.0 * a / N);
        if (t < T_K1 && a != N) bad = 1;
    }
    fprintf(txt, "\nreps %d (min over them), warm-up %d\nloadavg after: %s\n", reps, warm, la);

    /* shadow rays of the primary hits, in both orders */
    shadows sh;
    make_shadows(&sh, scene, cam, &ord[0], &r[T_K1][0]);
    static uint8_t occ[S_COUNT][2][N];
    memset(occ, 0, sizeof occ);
    static double ts[S_COUNT][2][200];
    for (int rep = -warm; rep < reps; rep++)
        for (int t = 0; t < S_COUNT; t++)
            for (int j = 0; j < 2; j++) {
                int k = ((rep + t) & 1) ? 1 - j : j;
                double a = now();
                trace_shadows(t, &ord[k], &sh, es, tree, occ[t][k]);
                double b = now();
                if (rep >= 0) ts[t][k][rep] = b - a;
            }
    double sstat[S_COUNT][2][2];
    int ssame[S_COUNT], ssame_k1[S_COUNT];
    uint32_t socc = 0;
    for (uint32_t i = 0; i < N; i++) socc += sh.has[i] && occ[S_K1][0][i];
    fprintf(txt, "\nshadow rays %u (%u occluded, by K1), towards the headlight\n%-28s %9s %9s %7s | %9s %9s %7s | %s\n",
            sh.n, socc, "tracer", "D min", "L min", "L/D", "D med", "L med", "L/D", "D-vs-L agreement; as K1 (D)");
    for (int t = 0; t < S_COUNT; t++) {
        double mn[2], md[2];
        for (int k = 0; k < 2; k++) {
            double v[200];
            memcpy(v, ts[t][k], reps * sizeof(double));
            qsort(v, reps, sizeof(double), cmpd);
            mn[k] = sh.n ? v[0] * 1e9 / sh.n : 0.0;
            md[k] = sh.n ? (reps % 2 ? v[reps / 2] : 0.5 * (v[reps / 2 - 1] + v[reps / 2])) * 1e9 / sh.n : 0.0;
            sstat[t][k][0] = mn[k];
            sstat[t][k][1] = md[k];
        }
        uint32_t agree = 0, as_k1 = 0;
        for (uint32_t i = 0; i < N; i++) {
            if (!sh.has[i]) continue;
            agree += occ[t][0][i] == occ[t][1][i];
            as_k1 += occ[t][0][i] == occ[S_K1][0][i];
        }
        ssame[t] = agree == sh.n;
        ssame_k1[t] = as_k1 == sh.n;
        if (!ssame[t] || (t == S_K16 && !ssame_k1[t])) bad = 1;
        fprintf(txt, "%-28s %9.1f %9.1f %7.3f | %9.1f %9.1f %7.3f | %.4f%%; %.4f%%\n", sname[t], mn[0], mn[1],
                mn[0] > 0.0 ? mn[1] / mn[0] : 0.0, md[0], md[1], md[0] > 0.0 ? md[1] / md[0] : 0.0,
                sh.n ? 100.0 * agree / sh.n : 100.0, sh.n ? 100.0 * as_k1 / sh.n : 100.0);
    }
    loadavg(la, sizeof la);

    if (json) {
        const char *base = strrchr(path, '/');
        printf("%s{\"scene\": ", first ? "" : ",\n");
        json_string(base ? base + 1 : path);
        printf(", \"triangles\": %llu, \"width\": %d, \"height\": %d, \"rays\": %d, "
               "\"hit_rays\": %u, \"reps\": %d, \"warmup\": %d, \"levels\": [",
               (unsigned long long)si.triangle_count, W, H, N, N - miss[T_K1], reps, warm);
        for (uint32_t c2 = 0; c2 < ord[1].ncall; c2++) printf("%s%u", c2 ? ", " : "", ord[1].call_n[c2]);
        printf("], \"loadavg_before\": \"%s\", \"loadavg_after\": \"%s\", \"tracers\": [", la0, la);
        for (int t = 0; t < T_COUNT; t++)
            printf("%s{\"tracer\": \"%s\", \"dense_ns_min\": %.2f, \"level_ns_min\": %.2f, "
                   "\"dense_ns_median\": %.2f, \"level_ns_median\": %.2f, \"same_hits\": %s, "
                   "\"same_triangles_as_k1\": %s}",
                   t ? ", " : "", tname[t], stat[t][0][0], stat[t][1][0], stat[t][0][1], stat[t][1][1],
                   same[t] ? "true" : "false", t <= T_K1 ? (same_k1[t] ? "true" : "false") : "null");
        printf("], \"shadow_rays\": %u, \"shadow_tracers\": [", sh.n);
        for (int t = 0; t < S_COUNT; t++)
            printf("%s{\"tracer\": \"%s\", \"dense_ns_min\": %.2f, \"level_ns_min\": %.2f, "
                   "\"dense_ns_median\": %.2f, \"level_ns_median\": %.2f, \"same_hits\": %s, "
                   "\"same_as_k1\": %s}",
                   t ? ", " : "", sname[t], sstat[t][0][0], sstat[t][1][0], sstat[t][0][1], sstat[t][1][1],
                   ssame[t] ? "true" : "false", ssame_k1[t] ? "true" : "false");
        printf("]}");
        fflush(stdout);
    }
    free(sh.ray);
    free(sh.has);
    for (int k = 0; k < 2; k++) order_free(&ord[k]);
    for (int t = 0; t < T_COUNT; t++)
        for (int k = 0; k < 2; k++) res_free(&r[t][k]);
#ifdef KDRT_HAVE_EMBREE
    rtcReleaseScene(es);
    rtcReleaseDevice(dev);
#endif
    kdrt_camera_release(cam);
    kdrt_tree_release(tree);
    kdrt_scene_release(scene);
    if (bad) fprintf(stderr, "bench_level_order: the hits differ between orders or libkdrt tracers\n");
    return bad;
}

int main(int argc, char **argv)
{
    static const char usage[] = "usage: bench_level_order [--json] [--reps N] [--warmup N] SCENE.obj[.gz] ...\n";
    int reps = 41, warm = 2, json = 0, n = 0, bad = 0, unknown = 0;
    const char **scenes = xmalloc((size_t)argc * sizeof *scenes);
    for (int i = 1; i < argc; i++) {
        if (!strcmp(argv[i], "--json")) json = 1;
        else if (!strcmp(argv[i], "--reps") && i + 1 < argc) reps = atoi(argv[++i]);
        else if (!strcmp(argv[i], "--warmup") && i + 1 < argc) warm = atoi(argv[++i]);
        else if (argv[i][0] == '-') unknown = 1;
        else scenes[n++] = argv[i];
    }
    if (unknown || n == 0) {
        fputs(usage, stderr);
        return 2;
    }
    if (reps > 200 || reps < 1 || warm < 0) {
        fprintf(stderr, "bench_level_order: --reps must be 1 .. 200 and --warmup at least 0\n");
        return 2;
    }
    if (json) printf("[");
    int first = 1;
    for (int i = 0; i < n; i++) {
        const int rc = run_scene(scenes[i], reps, warm, json, first);
        if (rc < 0) {
            bad = 1;
            continue;
        }
        first = 0;
        if (rc > 0 && !json) bad = 1;
    }
    if (json) printf("]\n");
    free(scenes);
    return bad;
}
