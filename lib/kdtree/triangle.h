/* triangle.h - the 48-byte per-triangle record and the two ray/triangle tests that read it.
 *
 * Two tests are implemented; the issue asks to measure both and keep the winner:
 *
 *   KDRT__TRI_WATERTIGHT  Woop, Benthin & Wald, "Watertight Ray/Triangle Intersection", JCGT 2(1)
 *                         2013. The record holds the three vertices exactly as the scene stores
 *                         them; the ray is translated to the origin and sheared so that it runs
 *                         along +z (kdrt__wt_ray), and the 2D edge functions U, V, W decide the
 *                         hit. A shared edge is evaluated from the same two transformed vertices
 *                         by both of its triangles, with opposite sign and bit-identical
 *                         magnitude, so a ray through an edge or vertex can never slip between
 *                         two triangles. Edge functions that round to 0 are recomputed in double,
 *                         where the products of floats are exact (sec. 3 of the paper).
 *
 *   KDRT__TRI_WALD        The projection test of Wald's PhD thesis (2004, sec. 7.1): project onto
 *                         the plane orthogonal to the dominant normal axis k, compute t from the
 *                         scaled plane equation, then the barycentrics from precomputed 2D edge
 *                         equations. Fewer operations, but each triangle rounds its own
 *                         barycentrics, so rays through shared edges can miss both triangles.
 *
 * Measured with tests/bench/bench_rays: the watertight test is the default; see the comment
 * at the top of triangle.c for the figures. The projection test stays available to the
 * benchmarks and tests through kdrt__intersect_with (traverse.h).
 *
 * The rounding arguments require that a*b - c*d is evaluated as two rounded products and a
 * rounded difference: files including this header must not let the compiler contract to FMA. */
#ifndef KDRT_TRIANGLE_H
#define KDRT_TRIANGLE_H

#include "kdtree/kdtree.h"

#include <math.h>
#include <string.h>
#if defined(__SSE2__)
#include <xmmintrin.h>
#endif

/* gcc contracts only in GNU dialects (-ffp-contract=fast); the project builds with -std=c99,
 * where it is off. clang contracts within expressions by default, hence the pragma. */
#if defined(__clang__)
#  pragma clang fp contract(off)
#endif

typedef enum kdrt__tri_test {
    KDRT__TRI_WATERTIGHT = 0,
    KDRT__TRI_WALD = 1
} kdrt__tri_test;

/* The test of the tree's own queries. The leaf rows (leafrows.c) hold the watertight test's
 * records (the vertices); the projection test is reached through kdrt__intersect_with. */
#define KDRT__TRI_DEFAULT KDRT__TRI_WATERTIGHT

/* Fill a triangle_count array of records for the given test (kdrt__tris_build in kdtree.h builds
 * KDRT__TRI_DEFAULT). *out is freed with kdrt__aligned_free. */
kdrt_status kdrt__tris_build_as(const kdrt_scene *scene, kdrt__tri_test test, kdrt__tri **out);

/* Record of one triangle from its three vertices. */
void kdrt__tri_make_watertight(kdrt__tri *tri, const float a[3], const float b[3], const float c[3]);
void kdrt__tri_make_wald(kdrt__tri *tri, const float a[3], const float b[3], const float c[3]);

/* ------------------------------------------------------------------------------------------ */
/* Per-ray precomputation                                                                      */
/* ------------------------------------------------------------------------------------------ */

typedef struct kdrt__wt_ray {
    float org[3];
    int kx, ky, kz;       /* kz: largest |dir| component; kx, ky swapped when dir[kz] < 0 so
                             that the winding (the sign of U, V, W) is preserved */
    float sx, sy, sz;     /* shear: dir[kx]/dir[kz], dir[ky]/dir[kz], 1/dir[kz] */
    float org_dir[6];     /* org, dir for the projection test */
    float okx, oky, okz;  /* org[kx], org[ky], org[kz] */
} kdrt__wt_ray;

/* Inlined into every query (out of line it was a call with spills at each ray setup). The
 * three quotients are one packed division where SSE is available: divps rounds each lane as
 * divss does, so the values are the same bit for bit. */
static inline __attribute__((always_inline)) void kdrt__wt_ray_init(kdrt__wt_ray *r, const float org[3],
                                                                    const float dir[3])
{
    float ax = fabsf(dir[0]), ay = fabsf(dir[1]), az = fabsf(dir[2]);
    int kz = ax >= ay ? (ax >= az ? 0 : 2) : (ay >= az ? 1 : 2);
    int kx = kz == 2 ? 0 : kz + 1;
    int ky = kx == 2 ? 0 : kx + 1;
    if (dir[kz] < 0.0f) {
        int swap = kx;
        kx = ky;
        ky = swap;
    }
    r->kx = kx;
    r->ky = ky;
    r->kz = kz;
#if defined(__SSE2__)
    float q[4];
    _mm_storeu_ps(q, _mm_div_ps(_mm_setr_ps(dir[kx], dir[ky], 1.0f, 0.0f), _mm_set1_ps(dir[kz])));
    r->sx = q[0];
    r->sy = q[1];
    r->sz = q[2];
#else
    r->sx = dir[kx] / dir[kz];
    r->sy = dir[ky] / dir[kz];
    r->sz = 1.0f / dir[kz];
#endif
    r->okx = org[kx];
    r->oky = org[ky];
    r->okz = org[kz];
    for (int i = 0; i < 3; i++) {
        r->org[i] = org[i];
        r->org_dir[i] = org[i];
        r->org_dir[3 + i] = dir[i];
    }
}

/* ------------------------------------------------------------------------------------------ */
/* Watertight test (Woop et al. 2013, fig. 2, without backface culling)                        */
/* ------------------------------------------------------------------------------------------ */

/* Distance along the ray to the plane of the triangle p[0..8] (see the watertight test). */
static inline double kdrt__tri_plane_t(const float *p, const kdrt__wt_ray *r)
{
    const double e1x = (double)p[3] - p[0], e1y = (double)p[4] - p[1], e1z = (double)p[5] - p[2];
    const double e2x = (double)p[6] - p[0], e2y = (double)p[7] - p[1], e2z = (double)p[8] - p[2];
    const double nx = e1y * e2z - e1z * e2y, ny = e1z * e2x - e1x * e2z, nz = e1x * e2y - e1y * e2x;
    const double ox = (double)p[0] - r->org[0], oy = (double)p[1] - r->org[1], oz = (double)p[2] - r->org[2];
    const float *d = r->org_dir + 3;
    return (ox * nx + oy * ny + oz * nz) / ((double)d[0] * nx + (double)d[1] * ny + (double)d[2] * nz);
}

/* The rest of the watertight test once the inside test has passed with edge functions U, V, W
 * (the triangle's record p): the determinant, t as the plane distance, the barycentrics.
 * Shared by the one-triangle test below and the four-triangle test of traverse.c, so both give
 * bit-identical hits. */
static inline int kdrt__tri_watertight_finish(const float *p, const kdrt__wt_ray *r, float U, float V,
                                              float W, float tnear, float tfar, float *t_out,
                                              float *u_out, float *v_out)
{
    const float det = U + V + W;
    if (det == 0.0f) return 0; /* ray in the triangle's plane, or a degenerate triangle */
    /* The inside test has decided the hit; t is not taken from the paper's scaled
     * T = U*Sz*az + V*Sz*bz + W*Sz*cz. Each edge function carries an absolute error of about
     * eps * |products|, i.e. eps * L^2 for a triangle of size L, while det is the projected area:
     * for a large, long or obliquely seen triangle close to the origin (interiors: sponza,
     * sibenik) T/det lost up to 2.6e-3 of t. Instead t is the plane distance
     * ((v0 - org) . n) / (dir . n), n = (v1 - v0) x (v2 - v0), in double: the differences of
     * floats are exact there and the products nearly so, so t is correct to a few ulp of float
     * whenever the hit is not grazing (where any t is ill-conditioned). It runs only for the few
     * triangles that pass the inside test. */
    double t = kdrt__tri_plane_t(p, r);
    /* The hit point lies in the triangle, so its t lies within the vertices' extent along the
     * dominant axis, [min, max] of Sz * (az, bz, cz). Where the inside test and the plane
     * disagree (a grazing triangle at a vertex or edge the ray passes by rounding) this keeps t
     * consistent with the decision, and with the cells holding the triangle, which the
     * traversal's early exit relies on. */
    const float *pz = p + r->kz;
    const float oz = r->okz;
    const float za = r->sz * (pz[0] - oz), zb = r->sz * (pz[3] - oz), zc = r->sz * (pz[6] - oz);
    const float zab_lo = za < zb ? za : zb, zab_hi = za < zb ? zb : za;
    const float zlo = zab_lo < zc ? zab_lo : zc, zhi = zab_hi > zc ? zab_hi : zc;
    t = t < (double)zlo ? (double)zlo : t;
    t = t > (double)zhi ? (double)zhi : t;
    if (!(t >= (double)tnear && t <= (double)tfar)) return 0; /* NaN (dir . n == 0) misses */
    const float rcp = 1.0f / det;
    *t_out = (float)t;
    *u_out = V * rcp;
    *v_out = W * rcp;
    return 1;
}

/* Hit of the ray with the triangle for t in [tnear, tfar]: writes t and the barycentrics of
 * vertices 1 and 2 (hit = (1-u-v) v0 + u v1 + v v2) and returns 1, else returns 0. */
static inline int kdrt__tri_hit_watertight(const kdrt__tri *tri, const kdrt__wt_ray *r, float tnear,
                                           float tfar, float *t_out, float *u_out, float *v_out)
{
    const float *p = tri->data;
    const int kx = r->kx, ky = r->ky, kz = r->kz;
    const float ox = r->okx, oy = r->oky, oz = r->okz, sx = r->sx, sy = r->sy;
    /* vertices relative to the origin, in the permuted frame */
    /* one pointer per component with constant offsets: three index registers, not nine */
    const float *px = p + kx, *py = p + ky, *pz = p + kz;
    const float ax = px[0] - ox, ay = py[0] - oy, az = pz[0] - oz;
    const float bx = px[3] - ox, by = py[3] - oy, bz = pz[3] - oz;
    const float cx = px[6] - ox, cy = py[6] - oy, cz = pz[6] - oz;
    /* shear onto the ray's 2D plane (eq. 1) */
    const float Ax = ax - sx * az, Ay = ay - sy * az;
    const float Bx = bx - sx * bz, By = by - sy * bz;
    const float Cx = cx - sx * cz, Cy = cy - sy * cz;
    /* scaled barycentrics: 2D edge functions */
    float U = Cx * By - Cy * Bx;
    float V = Ax * Cy - Ay * Cx;
    /* Most rejections are decided by two edges: strictly opposite signs have a negative
     * product (one multiply instead of four compares). A product that underflows to 0 does not
     * reject here, the exact sign test below does. */
    const float UV = U * V;
    if (UV < 0.0f) return 0;
    float W = Bx * Ay - By * Ax;
    if (KDRT__LIKELY(fabsf(UV * W) > 0.0f)) {
        /* Common case: no edge function is 0 (nor the products underflowed or are NaN), and U, V
         * have the same sign, so the signs are mixed exactly when W's sign bit differs from U's. */
        uint32_t bu, bw;
        memcpy(&bu, &U, sizeof bu);
        memcpy(&bw, &W, sizeof bw);
        if ((bu ^ bw) >> 31) return 0;
    } else {
        /* exact products in double decide the sign of a (near-)zero edge function */
        U = (float)((double)Cx * (double)By - (double)Cy * (double)Bx);
        V = (float)((double)Ax * (double)Cy - (double)Ay * (double)Cx);
        W = (float)((double)Bx * (double)Ay - (double)By * (double)Ax);
        /* mixed signs (not all >= 0 and not all <= 0) miss, either winding hits */
        if (((U < 0.0f) | (V < 0.0f) | (W < 0.0f)) & ((U > 0.0f) | (V > 0.0f) | (W > 0.0f))) return 0;
    }
    return kdrt__tri_watertight_finish(p, r, U, V, W, tnear, tfar, t_out, u_out, v_out);
}

/* ------------------------------------------------------------------------------------------ */
/* Projection test (Wald 2004, sec. 7.1)                                                       */
/* ------------------------------------------------------------------------------------------ */

/* Record layout: data[0..2] = n_u n_v n_d (normal scaled so that n_k = 1, n_d = n.a / n_k);
 * data[3] = k as uint32 bits (3 = degenerate, never hit); data[4..6] = b_nu b_nv b_d and
 * data[8..10] = c_nu c_nv c_d, the 2D line equations giving the barycentrics of vertices 1 and 2
 * from the hit point's (u, v) coordinates; data[7], data[11] = 0. */
static inline int kdrt__tri_hit_wald(const kdrt__tri *tri, const kdrt__wt_ray *r, float tnear,
                                     float tfar, float *t_out, float *u_out, float *v_out)
{
    static const int next[5] = {1, 2, 0, 1, 2};
    const float *p = tri->data;
    uint32_t k;
    memcpy(&k, &p[3], sizeof k);
    if (KDRT__UNLIKELY(k > 2)) return 0;
    const int ku = next[k], kv = next[k + 1];
    const float *o = r->org_dir, *d = r->org_dir + 3;
    const float denom = d[k] + p[0] * d[ku] + p[1] * d[kv];
    const float t = (p[2] - o[k] - p[0] * o[ku] - p[1] * o[kv]) / denom;
    if (!(t >= tnear && t <= tfar)) return 0; /* also rejects denom == 0 (NaN or inf) */
    const float hu = o[ku] + t * d[ku], hv = o[kv] + t * d[kv];
    const float beta = p[4] * hu + p[5] * hv + p[6];
    if (!(beta >= 0.0f)) return 0;
    const float gamma = p[8] * hu + p[9] * hv + p[10];
    if (!(gamma >= 0.0f) || beta + gamma > 1.0f) return 0;
    *t_out = t;
    *u_out = beta;
    *v_out = gamma;
    return 1;
}

static inline int kdrt__tri_hit(kdrt__tri_test test, const kdrt__tri *tri, const kdrt__wt_ray *r,
                                float tnear, float tfar, float *t, float *u, float *v)
{
    return test == KDRT__TRI_WALD ? kdrt__tri_hit_wald(tri, r, tnear, tfar, t, u, v)
                                  : kdrt__tri_hit_watertight(tri, r, tnear, tfar, t, u, v);
}

#endif
