/* traverse.c - stack-based front-to-back kD-tree traversal with early exit.
 *
 * The classic recursive ray segment traversal (Havran's TA_B^rec, Wald's thesis sec. 7.2): each
 * stack entry is a subtree with the parametric interval [tmin, tmax] of the ray inside its cell.
 *
 * Correctness rules, which together make the tree as watertight as the triangle test:
 *  - Leaves test their triangles against [ray.tnear, best_t], not against the leaf's interval,
 *    and a subtree is skipped only when the ray enters its cell after best_t. A hit found
 *    outside the current cell is therefore never rejected, and the cell holding the closest
 *    hit point is always visited: perfect-split clipping (a triangle referenced only by the
 *    cells it overlaps) cannot lose a hit this way.
 *  - The near child is chosen by the sign of the direction, not by comparing t values, so a
 *    direction component of +-0 (inverse +-inf) still yields the right child; when the origin
 *    lies exactly in the split plane and the direction is parallel to it, (split - org) * inf
 *    is NaN and both children are visited, since the ray runs along their common face.
 *  - Children whose interval is empty only by rounding are still visited: the split distance
 *    is compared with a per-axis slack of 8 ulp of the coordinates' magnitude, in t units,
 *    which bounds the rounding of (split - org) * inv_dir.
 *
 * Where the time goes (callgrind, dragon, bench_rays' 256^2 primary rays, SAH tree of
 * kdrt_build_options_init): about 1780 instructions per closest-hit ray, 27 inner nodes at ~25
 * instructions each, 6 leaves, 13 triangle tests at ~44, the ray setup ~150 (before SSE2).
 * Simulated branch prediction puts ~26 mispredictions on a ray, two thirds of them on the inner-node cases and the
 * leaf exit: the loop is bound by the node-to-node chain and its branches, not by arithmetic.
 * Measured and kept: skipping an empty-leaf child when both children are crossed (-2%
 * instructions, +6% CPU throughput); the SSE2 slab setup. Measured and dropped: a branch-free
 * near/far select (-20%: the next node's address then waits for the comparison instead of being
 * speculated), prefetching the leaf's triangle records and the pushed child's children (no
 * gain on dragon or dragon-1600k).
 *
 * Leaves test their triangles four at a time (leaf4 below, SSE2), bit-identical to the
 * one-triangle test: closest-hit primary rays +12% on dragon and +8% on dragon-1600k at the
 * old C_I = 0.6, and with the larger leaves it makes worthwhile (C_I = 0.3, lib/api/tree.c)
 * +21% on both (4.10 -> 4.95 and 2.33 -> 2.85 Mrays/s, 512^2 rays, one thread, the same hits
 * bit for bit). Measured and dropped: re-ordering the node array into 128-byte blocks of the
 * pairs most likely visited (by the parents' surface area): callgrind with a 2 MiB last level
 * counted 48k instead of 51k node misses on 16k dragon-1600k rays, and no change in time; the
 * misses are in the triangle records (5.4 per ray) and the leaf lists, and are compulsory.
 *
 * Per ray now (counters in a scratch build, 256^2 primary rays of the bench_rays view, trees of
 * the C_I = 0.3 default): dragon 25.0 inner nodes, 3.4 leaves, 3.3 four-triangle batches (11.6
 * triangles); dragon-1600k 33.4 inner nodes, 4.3 leaves, 3.2 batches (11.3 triangles); before,
 * at C_I = 0.6 and one triangle at a time: 27.4 / 3.5 / 6.5 triangles and 35.7 / 4.5 / 6.4.
 * callgrind: 2050 instructions per ray on dragon-1600k (128^2 rays), 76% in the walk, 23% in
 * the leaves; the inner-node loop is now most of the time. Measured and dropped: eight
 * triangles at once with AVX (-march=native): +1-3%, not worth a second code path with
 * run-time dispatch; the sign bits in a register instead of a per-axis array (+1%, noise).
 *
 * Leaves are read from the leaf rows (lib/kdtree/leafrows.c: per leaf, each vertex coordinate of
 * its triangles in a row, then their indices), so four triangles are nine loads from one block
 * instead of an index run, four records and two transposes (leaf4_rows; leaf4 over the index
 * run and a record array stays for kdrt__intersect_with). Same hits bit for bit; dragon-1600k,
 * 512^2 primary rays, one thread: 2.79 -> 3.17 Mrays/s at about the same instruction count, the
 * shorter chain of cache misses.
 *
 * Packets (traverse_packet below): four or sixteen rays walked together, each getting bit for bit its one-ray
 * hit. The renderer and the batch queries use them. On 512^2 primary rays in 2 x 2 pixel blocks,
 * one thread, same run (a driver over kdrt__intersect4, best of 3; the machine is noisy):
 * bunny x1.6-1.8, dragon x1.5-1.7, dragon-1600k x1.2-1.4 over one ray at a time; random rays
 * (mixed signs, so one at a time) x0.9-1.0. In steps: the shared walk alone x1.3-1.4; testing each
 * leaf triangle against the four rays at once (leaf_rays4) instead of leaf4 once per ray, when
 * the rays share the dominant axis, and the ray setup done for the four rays in SSE lanes,
 * brought the rest.
 *
 * Code size. Everything here is always_inline, so each entry point held its own copies of the
 * walks it may fall back to: kdrt__intersect16 was 38 KB of code, more than the 32 KiB L1
 * instruction cache, and kdrt__occluded16 31 KB, and a renderer alternates between them packet by
 * packet. Now the packet walks call out-of-line copies, one per query kind, of the lone-lane walk
 * (walk1_rows_*), of a group's leaf test (leaf_group_*) and of the four-ray fallback
 * (group_hits_*): 8.8 KB and 7.4 KB. Callgrind (bench_progressive --frame, bunny, 512^2, one
 * thread, caches of docs/progressive-cost.md), per pixel: kdrt_render() 1249.5 -> 1216.3
 * instructions and 1.78 -> 1.26 L1i misses; a job frame 1347.2 -> 1318.2 and 4.17 -> 3.74 (with
 * progressive.c's item_pixels change of the same commit). On dragon-1600k, where more of the walk
 * is lone lanes, the calls cost more than they save: 1457.3 -> 1464.4 for kdrt_render(). Timed in
 * one process, alternating frame by frame (a scratch harness that dlopen()s both libraries, not
 * kept; 60 frames each): kdrt_render() 3 % faster, a job frame 2 % faster. The hits are the same
 * bit for bit. */
#include "kdtree/traverse.h"

#include <float.h>
#include <string.h>
#if defined(__SSE2__)
#  include <emmintrin.h>
#  define KDRT__LEAF4 1
#else
#  define KDRT__LEAF4 0
#endif

#define PACKET_GROUPS 4   /* most groups of four rays in one packet (kdrt__intersect16) */

typedef struct stack_entry {
    uint32_t node;
    float tmin, tmax;
} stack_entry;

typedef struct ray_setup {
    float inv[4];     /* [3] unused (written by the vector setup) */
    float slack[4];
    uint32_t sign[3]; /* 1 when dir[axis] is negative (including -0): the near child is the right one */
    float t0, t1;     /* the ray clipped to the tree's bounds */
} ray_setup;

static inline float max3f(float a, float b, float c)
{
    float m = a > b ? a : b;
    return m > c ? m : c;
}

static inline int is_empty_leaf(kdrt__node n)
{
    return (n.bits & 3u) == KDRT__NODE_LEAF && n.word.prim_count == 0;
}

/* Validate the ray and clip it to the bounds (slab test). 0: the ray misses. */
static inline int ray_setup_init(ray_setup *s, const kdrt_tree *tree, const kdrt_ray *ray)
{
    const float *o = ray->org, *d = ray->dir;
    const float om = fabsf(o[0]) + fabsf(o[1]) + fabsf(o[2]);
    const float dm = fabsf(d[0]) + fabsf(d[1]) + fabsf(d[2]);
    /* written so that NaN fails every test */
    if (!(om < INFINITY) || !(dm > 0.0f && dm < INFINITY) || !(ray->tnear <= ray->tfar)) return 0;
    if (tree->node_count == 0 || tree->triangle_count == 0) return 0;
    float t0 = ray->tnear, t1 = ray->tfar;
#if defined(__SSE2__)
    /* The scalar loop below, one axis per lane with the same roundings; min and max take their
     * operands in the order that reproduces its NaN behaviour (minps/maxps return the second
     * operand when a comparison fails). Lane 3 is zeroed, which makes it a parallel slab that
     * the origin is inside: no constraint. */
    const __m128 keep = _mm_castsi128_ps(_mm_setr_epi32(-1, -1, -1, 0));
    const __m128 absm = _mm_castsi128_ps(_mm_set1_epi32(0x7fffffff));
    const __m128 O = _mm_and_ps(_mm_loadu_ps(o), keep);       /* org[0..2], tnear */
    const __m128 D = _mm_and_ps(_mm_loadu_ps(d), keep);       /* dir[0..2], tfar */
    const __m128 LO = _mm_and_ps(_mm_loadu_ps(tree->bounds_min), keep);
    const __m128 HI = _mm_and_ps(_mm_loadu_ps(tree->bounds_max), keep);
    const __m128 par = _mm_cmpeq_ps(D, _mm_setzero_ps());
    if (_mm_movemask_ps(_mm_and_ps(par, _mm_or_ps(_mm_cmplt_ps(O, LO), _mm_cmpgt_ps(O, HI))))) return 0;
    const int neg = _mm_movemask_ps(D); /* sign bits, -0 included */
    for (int a = 0; a < 3; a++) s->sign[a] = (uint32_t)(neg >> a) & 1u;
    const __m128 INV = _mm_div_ps(_mm_set1_ps(1.0f), D);
    const __m128 M = _mm_max_ps(_mm_max_ps(_mm_and_ps(O, absm), _mm_and_ps(LO, absm)), _mm_and_ps(HI, absm));
    const __m128 SLACK = _mm_andnot_ps(par, _mm_mul_ps(_mm_mul_ps(_mm_set1_ps(8.0f * FLT_EPSILON), M),
                                                       _mm_and_ps(INV, absm)));
    const __m128 TA = _mm_mul_ps(_mm_sub_ps(LO, O), INV), TB = _mm_mul_ps(_mm_sub_ps(HI, O), INV);
    __m128 TN = _mm_sub_ps(_mm_min_ps(TA, TB), SLACK), TF = _mm_add_ps(_mm_max_ps(TB, TA), SLACK);
    TN = _mm_or_ps(_mm_and_ps(par, _mm_set1_ps(-INFINITY)), _mm_andnot_ps(par, TN));
    TF = _mm_or_ps(_mm_and_ps(par, _mm_set1_ps(INFINITY)), _mm_andnot_ps(par, TF));
    __m128 T0 = _mm_max_ps(TN, _mm_set1_ps(t0)), T1 = _mm_min_ps(TF, _mm_set1_ps(t1));
    T0 = _mm_max_ps(T0, _mm_shuffle_ps(T0, T0, _MM_SHUFFLE(1, 0, 3, 2)));
    T0 = _mm_max_ps(T0, _mm_shuffle_ps(T0, T0, _MM_SHUFFLE(2, 3, 0, 1)));
    T1 = _mm_min_ps(T1, _mm_shuffle_ps(T1, T1, _MM_SHUFFLE(1, 0, 3, 2)));
    T1 = _mm_min_ps(T1, _mm_shuffle_ps(T1, T1, _MM_SHUFFLE(2, 3, 0, 1)));
    t0 = _mm_cvtss_f32(T0);
    t1 = _mm_cvtss_f32(T1);
    _mm_storeu_ps(s->inv, INV);
    _mm_storeu_ps(s->slack, SLACK);
#else
    for (int a = 0; a < 3; a++) {
        const float lo = tree->bounds_min[a], hi = tree->bounds_max[a];
        s->sign[a] = signbit(d[a]) ? 1u : 0u;
        s->inv[a] = 1.0f / d[a];
        if (d[a] == 0.0f) {
            /* parallel to the slab: inside or a miss; no t constraint */
            if (o[a] < lo || o[a] > hi) return 0;
            s->slack[a] = 0.0f;
            continue;
        }
        const float slack = 8.0f * FLT_EPSILON * max3f(fabsf(o[a]), fabsf(lo), fabsf(hi)) * fabsf(s->inv[a]);
        s->slack[a] = slack;
        const float ta = (lo - o[a]) * s->inv[a], tb = (hi - o[a]) * s->inv[a];
        const float tn = (ta < tb ? ta : tb) - slack, tf = (ta < tb ? tb : ta) + slack;
        if (tn > t0) t0 = tn; /* NaN (denormal direction) leaves the interval unchanged */
        if (tf < t1) t1 = tf;
    }
#endif
    if (!(t0 <= t1)) return 0;
    s->t0 = t0;
    s->t1 = t1;
    return 1;
}

/* Record j of a leaf block of count triangles (leafrows.c). */
static inline void row_record(const float *blk, uint32_t count, uint32_t j, kdrt__tri *t)
{
    for (uint32_t k = 0; k < 9; k++) t->data[k] = blk[k * count + j];
    t->data[9] = t->data[10] = t->data[11] = 0.0f;
}

/* One triangle test against the closest hit so far; 1 (and the closest hit updated) on a hit. */
static inline int tri_update(kdrt__tri_test test, const kdrt__tri *rec, uint32_t prim, const kdrt__wt_ray *r,
                             float tnear, float *best_t, float *best_u, float *best_v, uint32_t *best_prim)
{
    float t, u, v;
    if (!kdrt__tri_hit(test, rec, r, tnear, *best_t, &t, &u, &v)) return 0;
    *best_t = t;
    *best_u = u;
    *best_v = v;
    *best_prim = prim;
    return 1;
}

/* The triangles of a leaf block one at a time (the rows' watertight records), against the closest
 * hit so far; any hit: 1 at the first hit. */
static inline int leaf_rows_scalar(const float *blk, uint32_t count, const kdrt__wt_ray *r, const int any,
                                   float tnear, float *best_t, float *best_u, float *best_v, uint32_t *best_prim)
{
    const uint32_t *ids = (const uint32_t *)(blk + 9 * count);
    int found = 0;
    for (uint32_t j = 0; j < count; j++) {
        kdrt__tri rec;
        row_record(blk, count, j, &rec);
        if (tri_update(KDRT__TRI_WATERTIGHT, &rec, ids[j], r, tnear, best_t, best_u, best_v, best_prim)) {
            if (any) return 1;
            found = 1;
        }
    }
    return found;
}

#if KDRT__LEAF4
/* The watertight test of triangle.h on up to four triangles of a leaf at once (SSE2, one
 * triangle per lane): the same float operations in the same order as kdrt__tri_hit_watertight,
 * so every lane computes bit for bit the edge functions U, V, W that the one-triangle test
 * computes, and makes the same decision. Lanes that need the exact double-precision signs (an
 * edge function or a product of them 0, NaN or underflowed) are handed to the one-triangle test;
 * lanes that pass are finished by kdrt__tri_watertight_finish, in leaf order, against the
 * closest t so far: the hit is the one the scalar loop finds. Records are 48 bytes,
 * ax ay az bx | by bz cx cy | cz -, so two 16-byte loads and one 4-byte load per record, two
 * 4x4 transposes and one gather of the cz give each coordinate of the four triangles in one
 * register. Lanes past the leaf's end repeat its first triangle and are masked off. */
typedef struct wt4 {
    __m128 ox, oy, oz, sx, sy;
    int kz;
} wt4;

/* The four-triangle test always uses the cyclic order kx = kz + 1, ky = kz + 2 (mod 3), which
 * kdrt__wt_ray swaps when dir[kz] < 0 to keep the winding. Unswapped, every edge function comes
 * out exactly negated (x and y trade places in each a*b - c*d, and rounding is symmetric), so
 * the decisions, det = -(U+V+W), and u = V/det, v = W/det are bit for bit the same. The shear
 * and origin values are the ray's own, traded back when it swapped. */
static inline void wt4_init(wt4 *q, const kdrt__wt_ray *r)
{
    const int swapped = r->kx != (r->kz == 2 ? 0 : r->kz + 1);
    q->kz = r->kz;
    q->ox = _mm_set1_ps(swapped ? r->oky : r->okx);
    q->oy = _mm_set1_ps(swapped ? r->okx : r->oky);
    q->oz = _mm_set1_ps(r->okz);
    q->sx = _mm_set1_ps(swapped ? r->sy : r->sx);
    q->sy = _mm_set1_ps(swapped ? r->sx : r->sy);
}

/* Edge functions of four triangles whose coordinates are c[3 * vertex + axis], for the constant
 * permutation kx, ky, kz. */
static inline __attribute__((always_inline)) void edges4(const __m128 *c, const wt4 *q, const int kx,
                                                         const int ky, const int kz, __m128 *U,
                                                         __m128 *V, __m128 *W)
{
    const __m128 ax = _mm_sub_ps(c[kx], q->ox), ay = _mm_sub_ps(c[ky], q->oy), az = _mm_sub_ps(c[kz], q->oz);
    const __m128 bx = _mm_sub_ps(c[3 + kx], q->ox), by = _mm_sub_ps(c[3 + ky], q->oy), bz = _mm_sub_ps(c[3 + kz], q->oz);
    const __m128 cx = _mm_sub_ps(c[6 + kx], q->ox), cy = _mm_sub_ps(c[6 + ky], q->oy), cz = _mm_sub_ps(c[6 + kz], q->oz);
    const __m128 Ax = _mm_sub_ps(ax, _mm_mul_ps(q->sx, az)), Ay = _mm_sub_ps(ay, _mm_mul_ps(q->sy, az));
    const __m128 Bx = _mm_sub_ps(bx, _mm_mul_ps(q->sx, bz)), By = _mm_sub_ps(by, _mm_mul_ps(q->sy, bz));
    const __m128 Cx = _mm_sub_ps(cx, _mm_mul_ps(q->sx, cz)), Cy = _mm_sub_ps(cy, _mm_mul_ps(q->sy, cz));
    *U = _mm_sub_ps(_mm_mul_ps(Cx, By), _mm_mul_ps(Cy, Bx));
    *V = _mm_sub_ps(_mm_mul_ps(Ax, Cy), _mm_mul_ps(Ay, Cx));
    *W = _mm_sub_ps(_mm_mul_ps(Bx, Ay), _mm_mul_ps(By, Ax));
}

/* edges4 for the permutation of the dominant axis kz (constant per ray: predicted). */
static inline __attribute__((always_inline)) void edges4_kz(const __m128 *c, const wt4 *q, __m128 *U,
                                                            __m128 *V, __m128 *W)
{
    switch (q->kz) {
    case 0: edges4(c, q, 1, 2, 0, U, V, W); break;
    case 1: edges4(c, q, 2, 0, 1, U, V, W); break;
    default: edges4(c, q, 0, 1, 2, U, V, W); break;
    }
}

/* The one-triangle test's decisions for the lanes: reject UV < 0; if |UV W| > 0, reject when
 * the signs of U and W differ (pass otherwise), else (0, NaN, underflow) decide exactly. */
static inline __attribute__((always_inline)) void decide4(__m128 U, __m128 V, __m128 W, int lanes, int *pass,
                                                          int *exact)
{
    const __m128 UV = _mm_mul_ps(U, V);
    const __m128 abs_mask = _mm_castsi128_ps(_mm_set1_epi32(0x7fffffff));
    const int reject = _mm_movemask_ps(_mm_cmplt_ps(UV, _mm_setzero_ps()));
    const int common = _mm_movemask_ps(_mm_cmpgt_ps(_mm_and_ps(_mm_mul_ps(UV, W), abs_mask), _mm_setzero_ps()));
    const int sign_differs = _mm_movemask_ps(_mm_xor_ps(U, W));
    *pass = lanes & ~reject & common & ~sign_differs;
    *exact = lanes & ~reject & ~common;
}

/* The lanes of four triangles that passed the inside test (pass) or need its exact decision
 * (exact), finished in lane order against the closest t so far; rec[i] is lane i's record. */
static inline __attribute__((always_inline)) int finish4(__m128 U, __m128 V, __m128 W, int pass, int exact,
                                                         const uint32_t *ids, const kdrt__tri *const *rec,
                                                         const kdrt__wt_ray *r, const int any, float tnear,
                                                         float *best_t, float *best_u, float *best_v,
                                                         uint32_t *best_prim)
{
    float Us[4], Vs[4], Ws[4];
    _mm_storeu_ps(Us, U);
    _mm_storeu_ps(Vs, V);
    _mm_storeu_ps(Ws, W);
    int found = 0;
    for (int m = pass | exact; m; m &= m - 1) {
        const int i = __builtin_ctz((unsigned)m);
        /* The closest hit so far met again in another leaf (perfect splits reference a triangle
         * in every cell it overlaps): the test would give the same t, u, v bit for bit, and
         * updating with them changes nothing, so skip it (its t, in double, is the costly part). */
        if (!any && ids[i] == *best_prim) continue;
        float t, u, v;
        const int h = (exact >> i) & 1
                          ? kdrt__tri_hit_watertight(rec[i], r, tnear, *best_t, &t, &u, &v)
                          : kdrt__tri_watertight_finish(rec[i]->data, r, Us[i], Vs[i], Ws[i], tnear, *best_t, &t, &u, &v);
        if (h) {
            if (any) return 1;
            *best_t = t;
            *best_u = u;
            *best_v = v;
            *best_prim = ids[i];
            found = 1;
        }
    }
    return found;
}

/* Records and indices of a leaf given as a leaf_refs run and a record array. */
static inline __attribute__((always_inline)) int leaf4(const kdrt__tri *tris, const uint32_t *ids,
                                                       uint32_t n, const kdrt__wt_ray *r, const wt4 *q,
                                                       const int any, float tnear, float *best_t,
                                                       float *best_u, float *best_v, uint32_t *best_prim)
{
    const kdrt__tri *p[4];
    p[0] = &tris[ids[0]];
    p[1] = n > 1 ? &tris[ids[1]] : p[0];   /* lanes beyond n repeat triangle 0, masked off */
    p[2] = n > 2 ? &tris[ids[2]] : p[0];
    p[3] = n > 3 ? &tris[ids[3]] : p[0];
    __m128 c[9];
    c[0] = _mm_loadu_ps(p[0]->data);
    c[1] = _mm_loadu_ps(p[1]->data);
    c[2] = _mm_loadu_ps(p[2]->data);
    c[3] = _mm_loadu_ps(p[3]->data);
    _MM_TRANSPOSE4_PS(c[0], c[1], c[2], c[3]);   /* ax ay az bx */
    c[4] = _mm_loadu_ps(p[0]->data + 4);
    c[5] = _mm_loadu_ps(p[1]->data + 4);
    c[6] = _mm_loadu_ps(p[2]->data + 4);
    c[7] = _mm_loadu_ps(p[3]->data + 4);
    _MM_TRANSPOSE4_PS(c[4], c[5], c[6], c[7]);   /* by bz cx cy */
    c[8] = _mm_movelh_ps(_mm_unpacklo_ps(_mm_load_ss(p[0]->data + 8), _mm_load_ss(p[1]->data + 8)),
                         _mm_unpacklo_ps(_mm_load_ss(p[2]->data + 8), _mm_load_ss(p[3]->data + 8)));   /* cz */
    __m128 U, V, W;
    edges4_kz(c, q, &U, &V, &W);
    int pass, exact;
    decide4(U, V, W, (1 << n) - 1, &pass, &exact);
    if (KDRT__LIKELY((pass | exact) == 0)) return 0;
    return finish4(U, V, W, pass, exact, ids, p, r, any, tnear, best_t, best_u, best_v, best_prim);
}

/* Triangles i .. i+3 (those below count) of a leaf block: nine loads, no transposes. */
static inline __attribute__((always_inline)) int leaf4_rows(const float *blk, uint32_t count, uint32_t i,
                                                            const kdrt__wt_ray *r, const wt4 *q, const int any,
                                                            float tnear, float *best_t, float *best_u,
                                                            float *best_v, uint32_t *best_prim)
{
    const uint32_t n = count - i < 4 ? count - i : 4;
    __m128 c[9];
    for (uint32_t k = 0; k < 9; k++) c[k] = _mm_loadu_ps(blk + k * count + i);
    __m128 U, V, W;
    edges4_kz(c, q, &U, &V, &W);
    int pass, exact;
    decide4(U, V, W, (1 << n) - 1, &pass, &exact);
    const int m = pass | exact;
    if (KDRT__LIKELY(m == 0)) return 0;
    kdrt__tri tmp[4];
    const kdrt__tri *rec[4] = {&tmp[0], &tmp[1], &tmp[2], &tmp[3]};
    for (int l = m; l; l &= l - 1) row_record(blk, count, i + (uint32_t)__builtin_ctz((unsigned)l), &tmp[__builtin_ctz((unsigned)l)]);
    return finish4(U, V, W, pass, exact, (const uint32_t *)(blk + 9 * count) + i, rec, r, any, tnear, best_t,
                   best_u, best_v, best_prim);
}
#endif

#if KDRT__LEAF4
/* The four-triangle test turned around for packets: one triangle against four rays (one per
 * lane) that share the dominant axis kz. Each lane runs the float operations of leaf4's lane for
 * this triangle (edges4 with the ray's own constants), decides as leaf4 does and finishes with
 * the same functions, triangle after triangle in leaf order against its own best t, so its hit is
 * the one leaf4 (and the one-triangle loop) finds for that ray. Returns the lanes that found a
 * hit (any: they stop). */
static inline void wt4_lanes(wt4 *p, const wt4 *q, int valid)
{
    float v[5][4];
    for (int i = 0; i < 4; i++) {
        const wt4 *l = &q[(valid >> i) & 1 ? i : __builtin_ctz((unsigned)valid)];
        v[0][i] = _mm_cvtss_f32(l->ox);
        v[1][i] = _mm_cvtss_f32(l->oy);
        v[2][i] = _mm_cvtss_f32(l->oz);
        v[3][i] = _mm_cvtss_f32(l->sx);
        v[4][i] = _mm_cvtss_f32(l->sy);
    }
    p->ox = _mm_loadu_ps(v[0]);
    p->oy = _mm_loadu_ps(v[1]);
    p->oz = _mm_loadu_ps(v[2]);
    p->sx = _mm_loadu_ps(v[3]);
    p->sy = _mm_loadu_ps(v[4]);
    p->kz = q[__builtin_ctz((unsigned)valid)].kz;
}

static inline __attribute__((always_inline)) int leaf_rays4(const float *blk,
                                                            uint32_t count, const kdrt__wt_ray *tr,
                                                            const wt4 *qp, int m, const int any,
                                                            const kdrt_ray *rays, float *best_t,
                                                            float *best_u, float *best_v,
                                                            uint32_t *best_prim)
{
    int found = 0;
    const uint32_t *ids = (const uint32_t *)(blk + 9 * count);
    for (uint32_t j = 0; j < count && m; j++) {
        __m128 c[9];
        for (uint32_t k = 0; k < 9; k++) c[k] = _mm_set1_ps(blk[k * count + j]);   /* a load and a shuffle */
        __m128 U, V, W;
        edges4_kz(c, qp, &U, &V, &W);
        int pass, exact;
        decide4(U, V, W, m, &pass, &exact);
        int h = pass | exact;
        if (KDRT__LIKELY(h == 0)) continue;
        float Us[4], Vs[4], Ws[4];
        _mm_storeu_ps(Us, U);
        _mm_storeu_ps(Vs, V);
        _mm_storeu_ps(Ws, W);
        kdrt__tri rec;
        row_record(blk, count, j, &rec);
        while (h) {
            const int l = __builtin_ctz((unsigned)h);
            h &= h - 1;
            if (!any && ids[j] == best_prim[l]) continue;   /* met again: see leaf4 */
            float t, u, v;
            const int hit = (exact >> l) & 1
                                ? kdrt__tri_hit_watertight(&rec, &tr[l], rays[l].tnear, best_t[l], &t, &u, &v)
                                : kdrt__tri_watertight_finish(rec.data, &tr[l], Us[l], Vs[l], Ws[l], rays[l].tnear,
                                                              best_t[l], &t, &u, &v);
            if (!hit) continue;
            found |= 1 << l;
            if (any) {
                m &= ~(1 << l);
                continue;
            }
            best_t[l] = t;
            best_u[l] = u;
            best_v[l] = v;
            best_prim[l] = ids[j];
        }
    }
    return found;
}
#endif

/* Exhaustive loop over every triangle (tris) or every leaf entry (the leaf rows, tris NULL), used
 * only if the tree is deeper than the stack. */
static int brute_force(const kdrt_tree *tree, const kdrt__tri *tris, kdrt__tri_test test, int any,
                       const kdrt__wt_ray *r, float tnear, float tfar, kdrt_hit *hit)
{
    uint32_t prim = KDRT_INVALID_ID;
    if (tris) {
        for (uint32_t i = 0; i < tree->triangle_count; i++)
            if (tri_update(test, &tris[i], i, r, tnear, &tfar, &hit->u, &hit->v, &prim) && any) return 1;
    } else {
        for (uint32_t i = 0; i < tree->node_count; i++) {
            const kdrt__node *nd = &tree->nodes[i];
            if (!kdrt__node_is_leaf(nd)) continue;
            const float *blk = tree->leaf_rows + (size_t)KDRT__ROW_FLOATS * kdrt__node_index(nd);
            if (leaf_rows_scalar(blk, nd->word.prim_count, r, any, tnear, &tfar, &hit->u, &hit->v, &prim) && any)
                return 1;
        }
    }
    hit->t = tfar;
    hit->prim = prim;
    return prim != KDRT_INVALID_ID;
}

#if !KDRT__LEAF4
typedef struct wt4 wt4;   /* the four-triangle test's constants: SSE only */
#endif

/* One ray's front-to-back walk of the subtree at idx, entered over [tmin, tmax], with an empty
 * stack of cap entries, keeping its best hit in best_*; returns when the subtree is done (0) or
 * an any-hit query found its hit (1). Pushes beyond cap are dropped and set *overflow (the
 * caller must then answer otherwise). traverse() walks the whole tree with it; the packet walk
 * hands it a subtree that only one of its rays still enters, which then costs that ray's own
 * walk instead of the packet's per-node work for four groups. */
static inline __attribute__((always_inline)) int walk1(const kdrt_tree *tree, const kdrt__tri *tris,
                                                       const kdrt__tri_test test, const int any,
                                                       const ray_setup *s, const kdrt__wt_ray *tri_ray,
                                                       const wt4 *q, float tnear, uint32_t idx, float tmin, float tmax,
                                                       stack_entry *stack, int cap, int *overflow,
                                                       float *best_t_out, float *best_u_out, float *best_v_out,
                                                       uint32_t *best_prim_out)
{
    /* the best hit in locals, written back on return: 0.4 % fewer instructions per single ray
     * (callgrind, bunny) than updating it through the pointers */
    float bt = *best_t_out, bu = *best_u_out, bv = *best_v_out;
    uint32_t bp = *best_prim_out;
    float *best_t = &bt, *best_u = &bu, *best_v = &bv;
    uint32_t *best_prim = &bp;
    int found = 0;
    const kdrt__node *nodes = tree->nodes;
    const float *org = tri_ray->org;
    int sp = 0;
#if !KDRT__LEAF4
    (void)q;   /* the four-triangle test's constants: SSE only */
#endif

    for (;;) {
        kdrt__node n = nodes[idx];
        uint32_t axis = n.bits & 3u;
        while (axis != KDRT__NODE_LEAF) {
            const float tsplit = (n.word.split - org[axis]) * s->inv[axis];
            const uint32_t first = n.bits >> 2, sign = s->sign[axis];
            const uint32_t near = first + sign, far = first + (sign ^ 1u);
            const float slack = s->slack[axis];
            /* Comparisons written so that a NaN split distance (the ray lies in the plane)
             * takes the last case and visits both children. tmin - slack and tmax + slack do
             * not depend on the node, so they stay off the node-to-node latency chain. A
             * branch-free select was measured slower: it puts tmax on that chain, which branch
             * prediction hides. */
            if (tsplit < tmin - slack) {
                idx = far;  /* the ray enters this cell beyond the plane */
            } else if (tsplit > tmax + slack) {
                idx = near; /* the ray leaves this cell before the plane */
            } else {
                /* Both children. An empty leaf among them is skipped here rather than visited
                 * (one stack entry and a leaf exit fewer; SAH trees with the empty-space bonus
                 * cut off many). The two children share a cache line, so the look costs little. */
                const float lo = tsplit - slack, hi = tsplit + slack;
                if (KDRT__UNLIKELY(is_empty_leaf(nodes[near]))) {
                    tmin = lo > tmin ? lo : tmin;
                    idx = far;
                } else {
                    if (!is_empty_leaf(nodes[far])) {
                        if (KDRT__LIKELY(sp < cap)) {
                            stack[sp].node = far;
                            stack[sp].tmin = lo > tmin ? lo : tmin;
                            stack[sp].tmax = tmax;
                            sp++;
                        } else {
                            *overflow = 1;
                        }
                    }
                    tmax = hi < tmax ? hi : tmax;
                    idx = near;
                }
            }
            n = nodes[idx];
            axis = n.bits & 3u;
        }

        const uint32_t count = n.word.prim_count;
        if (!tris) {   /* the leaf rows */
            const float *blk = tree->leaf_rows + (size_t)KDRT__ROW_FLOATS * (n.bits >> 2);
#if KDRT__LEAF4
            for (uint32_t i = 0; i < count; i += 4)
                if (leaf4_rows(blk, count, i, tri_ray, q, any, tnear, best_t, best_u, best_v, best_prim) && any) {
                    found = 1;
                    goto out;
                }
#else
            if (leaf_rows_scalar(blk, count, tri_ray, any, tnear, best_t, best_u, best_v, best_prim) && any) {
                found = 1;
                goto out;
            }
#endif
        } else {
            const uint32_t *leaf = kdrt__leaf_ids(tree, &n);
#if KDRT__LEAF4
            if (test == KDRT__TRI_WATERTIGHT) {
                for (uint32_t i = 0; i < count; i += 4) {
                    const uint32_t k = count - i < 4 ? count - i : 4;
                    if (leaf4(tris, leaf + i, k, tri_ray, q, any, tnear, best_t, best_u, best_v, best_prim) && any) {
                        found = 1;
                        goto out;
                    }
                }
            } else
#endif
            for (uint32_t i = 0; i < count; i++)
                if (tri_update(test, &tris[leaf[i]], leaf[i], tri_ray, tnear, best_t, best_u, best_v, best_prim) && any) {
                    found = 1;
                    goto out;
                }
        }
        /* Next subtree whose cell the ray enters no later than best_t. The closest hit point
         * lies in some cell whose interval contains its t <= best_t, so a subtree entered after
         * best_t cannot hold it. This is the usual early exit (entries are front to back, so
         * after a hit inside this cell every entry is skipped), but it stays correct for the
         * sibling of a split plane the ray lies in, which shares the near child's interval:
         * stopping as soon as best_t <= tmax would wrongly skip it. */
        for (;;) {
            if (sp == 0) goto out;
            sp--;
            /* any hit: best_t stays tfar, and every entry starts before it (a push needs
             * tsplit - slack <= tmax <= tfar, up to rounding; an extra visit is harmless) */
            if (any || !(*best_t < stack[sp].tmin)) break;
        }
        idx = stack[sp].node;
        tmin = stack[sp].tmin;
        tmax = stack[sp].tmax;
    }
out:
    *best_t_out = bt;
    *best_u_out = bu;
    *best_v_out = bv;
    *best_prim_out = bp;
    return found;
}

#if KDRT__LEAF4
/* walk1 over the leaf rows, out of line, one copy per query kind (any: 0 closest hit, 1 any
 * hit), for the packet walks' lone lanes: the four- and sixteen-ray walks call it instead of each
 * holding an inlined copy. traverse() keeps its own inlined copy, since a call per single ray is
 * a cost on every ray. (One copy with the query kind as an argument cost 0.6 % more
 * instructions on a dragon-1600k frame.) */
#define WALK1_ROWS(name, any)                                                                              \
    static __attribute__((noinline)) int name(const kdrt_tree *tree, const ray_setup *s,                   \
                                              const kdrt__wt_ray *tri_ray, const wt4 *q, float tnear,      \
                                              uint32_t idx, float tmin, float tmax, stack_entry *stack,    \
                                              int cap, int *overflow, float *best_t, float *best_u,        \
                                              float *best_v, uint32_t *best_prim)                          \
    {                                                                                                      \
        return walk1(tree, NULL, KDRT__TRI_DEFAULT, any, s, tri_ray, q, tnear, idx, tmin, tmax, stack,     \
                     cap, overflow, best_t, best_u, best_v, best_prim);                                    \
    }
WALK1_ROWS(walk1_rows_closest, 0)
WALK1_ROWS(walk1_rows_any, 1)
#endif

/* The walk, instantiated per (test, any) with constant arguments. */
static inline __attribute__((always_inline)) int traverse(const kdrt_tree *tree, const kdrt__tri *tris,
                                                          const kdrt__tri_test test, const int any,
                                                          const kdrt_ray *ray, kdrt_hit *hit)
{
    ray_setup s;
    if (!ray_setup_init(&s, tree, ray)) return 0;
    stack_entry stack[KDRT__TRAVERSE_STACK];
    int overflow = 0;
    float best_t = ray->tfar, best_u = 0.0f, best_v = 0.0f;
    uint32_t best_prim = KDRT_INVALID_ID;
    kdrt__wt_ray tri_ray;
    kdrt__wt_ray_init(&tri_ray, ray->org, ray->dir);
#if KDRT__LEAF4
    wt4 q4, *q = &q4;
    wt4_init(q, &tri_ray);
#else
    const wt4 *q = NULL;
#endif
    if (walk1(tree, tris, test, any, &s, &tri_ray, q, ray->tnear, 0, s.t0, s.t1, stack, KDRT__TRAVERSE_STACK, &overflow,
              &best_t, &best_u, &best_v, &best_prim))
        return 1;   /* any hit */

    if (KDRT__UNLIKELY(overflow)) {   /* the brute-force pass restores correctness */
        kdrt_hit bf;
        if (any) return brute_force(tree, tris, test, 1, &tri_ray, ray->tnear, ray->tfar, &bf);
        if (brute_force(tree, tris, test, 0, &tri_ray, ray->tnear, ray->tfar, &bf)) {
            *hit = bf;
            return 1;
        }
        return 0;
    }
    if (best_prim == KDRT_INVALID_ID) return 0;
    if (!any) {
        hit->t = best_t;
        hit->u = best_u;
        hit->v = best_v;
        hit->prim = best_prim;
    }
    return 1;
}

#if KDRT__LEAF4
/* Rays walked together in packets of four or sixteen (Wald's packet traversal, thesis sec.
 * 7.2.3 / "Interactive rendering with coherent ray tracing", 2001), each ray visiting exactly the
 * nodes and leaves, in exactly the order, that its own walk above visits, with the same float
 * operations per ray (one ray per SSE lane, four lanes per group), so every ray gets the hit
 * traverse() gives it, bit for bit, ties included. The rays must share the direction signs (then
 * near and far children are the same for all); otherwise, or if the stack overflows, sixteen
 * rays go as four packets of four and four rays one by one.
 *
 * Per node, lane by lane: F = the ray enters beyond the plane (traverse() goes far), N = it
 * leaves before it (near), B = both. The packet goes near with N | B and keeps far for F | B: a
 * stack entry with F lanes resumed unconditionally (traverse() went there without a stack
 * entry) and B lanes resumed, as in traverse(), only if they enter the cell no later than their
 * best t. At a node with B lanes, lanes headed for an empty leaf drop out at once (visiting it
 * does nothing) and B lanes update tmin or tmax as traverse() does when it skips that leaf;
 * without B lanes the packet visits an empty leaf as traverse() does. Leaves test each triangle
 * against a group's rays at once (leaf_rays4) when they share the dominant axis, else run leaf4
 * once per active lane, each lane against its own best t. A subtree that only one lane enters
 * goes to that lane's own walk (walk1, with the lane's interval and best t): packets diverge
 * near the leaves, and a packet walk of a 16-ray packet (dragon-1600k, 512^2 job frame) spends
 * 44 % of its node steps with one lane left, 26 % in a one-shot frame. */
/* The one-ray setup (ray_setup_init) of four rays at once, one ray per lane: the same
 * operations in the same order (its axes' lanes become registers here, its horizontal max / min
 * a fixed sequence of the same max / min), so every lane gets the values of the one-ray setup.
 * Idle lanes read the first active ray. */
typedef struct group_setup {
    __m128 O[3], INV[3], SL[3], TMIN, TMAX, TFAR;
    int valid;
    int neg[3];   /* sign bits of the direction per axis, -0 included */
} group_setup;

static inline __attribute__((always_inline)) void group_setup_init(const kdrt_tree *tree, const kdrt_ray *rays,
                                                                   int lanes, group_setup *g)
{
    g->valid = 0;
    if (!lanes) {   /* an empty group: defined values for the lanes the walk computes and masks */
        const __m128 z = _mm_setzero_ps();
        for (int a = 0; a < 3; a++) g->O[a] = g->INV[a] = g->SL[a] = z;
        g->TMIN = g->TMAX = g->TFAR = z;
        g->neg[0] = g->neg[1] = g->neg[2] = 0;
        return;
    }
    const kdrt_ray *rp[4];
    for (int i = 0; i < 4; i++) rp[i] = (lanes >> i) & 1 ? &rays[i] : &rays[__builtin_ctz((unsigned)lanes)];
    __m128 *O = g->O, *D = g->INV, TNEAR;   /* INV holds the directions until they are inverted */
    O[0] = _mm_loadu_ps(rp[0]->org);
    O[1] = _mm_loadu_ps(rp[1]->org);
    O[2] = _mm_loadu_ps(rp[2]->org);
    TNEAR = _mm_loadu_ps(rp[3]->org);
    _MM_TRANSPOSE4_PS(O[0], O[1], O[2], TNEAR);   /* org x, y, z and tnear per lane */
    D[0] = _mm_loadu_ps(rp[0]->dir);
    D[1] = _mm_loadu_ps(rp[1]->dir);
    D[2] = _mm_loadu_ps(rp[2]->dir);
    g->TFAR = _mm_loadu_ps(rp[3]->dir);
    _MM_TRANSPOSE4_PS(D[0], D[1], D[2], g->TFAR);
    const __m128 absm = _mm_castsi128_ps(_mm_set1_epi32(0x7fffffff));
    const __m128 inf = _mm_set1_ps(INFINITY), zero = _mm_setzero_ps();
    const __m128 om = _mm_add_ps(_mm_add_ps(_mm_and_ps(O[0], absm), _mm_and_ps(O[1], absm)), _mm_and_ps(O[2], absm));
    const __m128 dm = _mm_add_ps(_mm_add_ps(_mm_and_ps(D[0], absm), _mm_and_ps(D[1], absm)), _mm_and_ps(D[2], absm));
    int valid = lanes & _mm_movemask_ps(_mm_and_ps(_mm_and_ps(_mm_cmplt_ps(om, inf), _mm_cmpgt_ps(dm, zero)),
                                                   _mm_and_ps(_mm_cmplt_ps(dm, inf), _mm_cmple_ps(TNEAR, g->TFAR))));
    __m128 T0[3], T1[3];
    for (int a = 0; a < 3; a++) {
        const __m128 LO = _mm_set1_ps(tree->bounds_min[a]), HI = _mm_set1_ps(tree->bounds_max[a]);
        const __m128 par = _mm_cmpeq_ps(D[a], zero);
        valid &= ~_mm_movemask_ps(_mm_and_ps(par, _mm_or_ps(_mm_cmplt_ps(O[a], LO), _mm_cmpgt_ps(O[a], HI))));
        g->neg[a] = _mm_movemask_ps(D[a]);
        const __m128 INV = _mm_div_ps(_mm_set1_ps(1.0f), D[a]);
        const __m128 M = _mm_max_ps(_mm_max_ps(_mm_and_ps(O[a], absm), _mm_and_ps(LO, absm)), _mm_and_ps(HI, absm));
        g->SL[a] = _mm_andnot_ps(par, _mm_mul_ps(_mm_mul_ps(_mm_set1_ps(8.0f * FLT_EPSILON), M), _mm_and_ps(INV, absm)));
        const __m128 TA = _mm_mul_ps(_mm_sub_ps(LO, O[a]), INV), TB = _mm_mul_ps(_mm_sub_ps(HI, O[a]), INV);
        __m128 TN = _mm_sub_ps(_mm_min_ps(TA, TB), g->SL[a]), TF = _mm_add_ps(_mm_max_ps(TB, TA), g->SL[a]);
        TN = _mm_or_ps(_mm_and_ps(par, _mm_set1_ps(-INFINITY)), _mm_andnot_ps(par, TN));
        TF = _mm_or_ps(_mm_and_ps(par, inf), _mm_andnot_ps(par, TF));
        T0[a] = _mm_max_ps(TN, TNEAR);
        T1[a] = _mm_min_ps(TF, g->TFAR);
        D[a] = INV;
    }
    /* the one-ray setup's fourth lane, a parallel slab that holds the origin */
    const __m128 T0w = _mm_max_ps(_mm_set1_ps(-INFINITY), TNEAR), T1w = _mm_min_ps(inf, g->TFAR);
    g->TMIN = _mm_max_ps(_mm_max_ps(T0[0], T0[1]), _mm_max_ps(T0[2], T0w));
    g->TMAX = _mm_min_ps(_mm_min_ps(T1[0], T1[1]), _mm_min_ps(T1[2], T1w));
    g->valid = valid & _mm_movemask_ps(_mm_cmple_ps(g->TMIN, g->TMAX));
}

/* All-ones in the lanes of a 4-bit mask. */
static inline __m128 lanes_of(int mask)
{
    return _mm_castsi128_ps(_mm_cmpgt_epi32(_mm_and_si128(_mm_set1_epi32(mask), _mm_setr_epi32(1, 2, 4, 8)),
                                            _mm_setzero_si128()));
}

/* One group's lanes mg of a packet at a leaf: each triangle against the lanes at once
 * (leaf_rays4) when they share the dominant axis and are two or more, else leaf4_rows lane by
 * lane. Any hit: returns the lanes that found one. The packet walks (four and sixteen rays) call
 * it through the out-of-line copies below, one per query kind, once per group with lanes in the
 * leaf, instead of holding an inlined copy per group (see "Code size" at the top). */
static inline __attribute__((always_inline)) int leaf_group(const float *blk, uint32_t count, bool same_kz,
                                                            const kdrt__wt_ray *tr, const wt4 *qp, const wt4 *q,
                                                            int mg, const int any, const kdrt_ray *rays,
                                                            float *best_t, float *best_u, float *best_v,
                                                            uint32_t *best_prim)
{
    if (same_kz && (mg & (mg - 1)))   /* two lanes or more */
        return leaf_rays4(blk, count, tr, qp, mg, any, rays, best_t, best_u, best_v, best_prim);
    int h = 0;
    for (int lm = mg; lm; lm &= lm - 1) {
        const int l = __builtin_ctz((unsigned)lm);
        for (uint32_t i = 0; i < count; i += 4)
            if (leaf4_rows(blk, count, i, &tr[l], &q[l], any, rays[l].tnear, &best_t[l], &best_u[l], &best_v[l],
                           &best_prim[l]) && any) {
                h |= 1 << l;
                break;
            }
    }
    return h;
}

#define LEAF_GROUP(name, any)                                                                              \
    static __attribute__((noinline)) int name(const float *blk, uint32_t count, bool same_kz,               \
                                              const kdrt__wt_ray *tr, const wt4 *qp, const wt4 *q, int mg,  \
                                              const kdrt_ray *rays, float *best_t, float *best_u,           \
                                              float *best_v, uint32_t *best_prim)                           \
    {                                                                                                       \
        return leaf_group(blk, count, same_kz, tr, qp, q, mg, any, rays, best_t, best_u, best_v, best_prim); \
    }
LEAF_GROUP(leaf_group_closest, 0)
LEAF_GROUP(leaf_group_any, 1)

typedef struct packet_entry {
    __m128 tmin[PACKET_GROUPS], tmax[PACKET_GROUPS];
    uint32_t node;
    int cond, uncond;   /* lane masks */
} packet_entry;

/* The packet walk over G groups of four rays (lane 4 g + i is rays[4 g + i]); returns the mask
 * of lanes hit, or -1 when the rays do not share their direction signs or the stack overflows
 * (then nothing was written). */
static inline __attribute__((always_inline)) int traverse_packet(const kdrt_tree *tree, const int any,
                                                                 const int G, const kdrt_ray *rays,
                                                                 int lanes, kdrt_hit *hits)
{
    if (tree->node_count == 0 || tree->triangle_count == 0 || !lanes) return 0;
    group_setup gs[PACKET_GROUPS];
    int valid = 0;
    for (int g = 0; g < G; g++) {
        group_setup_init(tree, rays + 4 * g, (lanes >> (4 * g)) & 15, &gs[g]);
        valid |= gs[g].valid << (4 * g);
    }
    if (!valid) return 0;
    uint32_t sign[3];
    for (int a = 0; a < 3; a++) {
        /* the near child is the same for every lane only if they share the direction's signs */
        int neg = 0;
        for (int g = 0; g < G; g++) neg |= (gs[g].neg[a] & gs[g].valid) << (4 * g);
        if (neg != 0 && neg != valid) return -1;
        sign[a] = neg != 0;
    }
    kdrt__wt_ray tr[4 * PACKET_GROUPS];
    wt4 q[4 * PACKET_GROUPS], qp[PACKET_GROUPS];
    float best_t[4 * PACKET_GROUPS], best_u[4 * PACKET_GROUPS], best_v[4 * PACKET_GROUPS];
    uint32_t best_prim[4 * PACKET_GROUPS];
    bool same_kz[PACKET_GROUPS];
    __m128 TMIN[PACKET_GROUPS], TMAX[PACKET_GROUPS];
    for (int g = 0; g < G; g++) {
        _mm_storeu_ps(best_t + 4 * g, gs[g].TFAR);
        TMIN[g] = gs[g].TMIN;
        TMAX[g] = gs[g].TMAX;
        same_kz[g] = true;
        int kz0 = -1;
        for (int i = 4 * g; i < 4 * g + 4; i++) {
            best_u[i] = best_v[i] = 0.0f;
            best_prim[i] = KDRT_INVALID_ID;
            if (!((valid >> i) & 1)) continue;
            kdrt__wt_ray_init(&tr[i], rays[i].org, rays[i].dir);
            wt4_init(&q[i], &tr[i]);
            if (kz0 < 0) kz0 = q[i].kz;
            same_kz[g] = same_kz[g] && q[i].kz == kz0;
        }
        same_kz[g] = same_kz[g] && gs[g].valid;
        if (same_kz[g]) wt4_lanes(&qp[g], q + 4 * g, gs[g].valid);
        else memset(&qp[g], 0, sizeof qp[g]);   /* unused */
    }
    const kdrt__node *nodes = tree->nodes;
    const float *rows = tree->leaf_rows;
    packet_entry stack[KDRT__TRAVERSE_STACK];
    stack_entry solo[KDRT__TRAVERSE_STACK];   /* walk1's, for a lone lane */
    int sp = 0, done = 0;   /* done: any-hit lanes that found their hit */
    uint32_t idx = 0;
    int m = valid;

    for (;;) {
        kdrt__node n = nodes[idx];
        uint32_t axis = n.bits & 3u;
        while (axis != KDRT__NODE_LEAF) {
            if (!(m & (m - 1))) {
                /* One lane left in this subtree: its own walk (walk1) from here costs a fraction
                 * of the packet's per-node work; it visits what the packet would visit for it. */
                const int l = __builtin_ctz((unsigned)m), g = l >> 2, i = l & 3;
                ray_setup s1;
                float v[4];
                for (int a = 0; a < 3; a++) {
                    _mm_storeu_ps(v, gs[g].INV[a]);
                    s1.inv[a] = v[i];
                    _mm_storeu_ps(v, gs[g].SL[a]);
                    s1.slack[a] = v[i];
                    s1.sign[a] = sign[a];
                }
                _mm_storeu_ps(v, TMIN[g]);
                const float t0 = v[i];
                _mm_storeu_ps(v, TMAX[g]);
                int overflow = 0;
                if ((any ? walk1_rows_any : walk1_rows_closest)(tree, &s1, &tr[l], &q[l], rays[l].tnear, idx, t0,
                                                                v[i], solo, KDRT__TRAVERSE_STACK - sp, &overflow,
                                                                &best_t[l], &best_u[l], &best_v[l], &best_prim[l])) {
                    done |= 1 << l;
                    best_prim[l] = 0;   /* any hit: only "hit" matters */
                }
                if (KDRT__UNLIKELY(overflow)) return -1;
                m = 0;
                break;
            }
            const __m128 split = _mm_set1_ps(n.word.split);
            __m128 TS[PACKET_GROUPS];
            int F = 0, N = 0;
            for (int g = 0; g < G; g++) {
                TS[g] = _mm_mul_ps(_mm_sub_ps(split, gs[g].O[axis]), gs[g].INV[axis]);
                F |= _mm_movemask_ps(_mm_cmplt_ps(TS[g], _mm_sub_ps(TMIN[g], gs[g].SL[axis]))) << (4 * g);
                N |= _mm_movemask_ps(_mm_cmpgt_ps(TS[g], _mm_add_ps(TMAX[g], gs[g].SL[axis]))) << (4 * g);
            }
            F &= m;
            N &= m & ~F;
            const int B = m & ~F & ~N;
            const uint32_t first = n.bits >> 2;
            const uint32_t near = first + sign[axis], far = first + (sign[axis] ^ 1u);
            if (KDRT__LIKELY(!B)) {
                /* every lane on one side: intervals unchanged; an empty leaf is visited as
                 * traverse() visits it (it does nothing) */
                if (!F) {
                    idx = near;
                } else if (!N) {
                    idx = far;
                } else {
                    if (KDRT__UNLIKELY(sp == KDRT__TRAVERSE_STACK)) return -1;
                    for (int g = 0; g < G; g++) {
                        stack[sp].tmin[g] = TMIN[g];
                        stack[sp].tmax[g] = TMAX[g];
                    }
                    stack[sp].node = far;
                    stack[sp].cond = 0;
                    stack[sp].uncond = F;
                    sp++;
                    m = N;
                    idx = near;
                }
                n = nodes[idx];
                axis = n.bits & 3u;
                continue;
            }
            const bool near_empty = is_empty_leaf(nodes[near]), far_empty = is_empty_leaf(nodes[far]);
            const int go_near = near_empty ? 0 : N | B;
            const int go_far = far_empty ? 0 : F | B;
            __m128 far_tmin[PACKET_GROUPS], BM[PACKET_GROUPS];
            for (int g = 0; g < G; g++) {
                BM[g] = lanes_of(B >> (4 * g));
                far_tmin[g] = _mm_or_ps(_mm_and_ps(BM[g], _mm_max_ps(_mm_sub_ps(TS[g], gs[g].SL[axis]), TMIN[g])),
                                        _mm_andnot_ps(BM[g], TMIN[g]));
            }
            if (go_near && go_far) {
                if (KDRT__UNLIKELY(sp == KDRT__TRAVERSE_STACK)) return -1;
                for (int g = 0; g < G; g++) {
                    stack[sp].tmin[g] = far_tmin[g];
                    stack[sp].tmax[g] = TMAX[g];
                }
                stack[sp].node = far;
                stack[sp].cond = B;
                stack[sp].uncond = F;
                sp++;
            }
            if (go_near) {
                for (int g = 0; g < G; g++) {
                    const __m128 HI = _mm_add_ps(TS[g], gs[g].SL[axis]);
                    TMAX[g] = _mm_or_ps(_mm_and_ps(BM[g], _mm_min_ps(HI, TMAX[g])), _mm_andnot_ps(BM[g], TMAX[g]));
                }
                m = go_near;
                idx = near;
            } else if (go_far) {
                for (int g = 0; g < G; g++) TMIN[g] = far_tmin[g];
                m = go_far;
                idx = far;
            } else {
                m = 0;
                break;   /* every lane reached an empty leaf */
            }
            n = nodes[idx];
            axis = n.bits & 3u;
        }

        const uint32_t count = m ? n.word.prim_count : 0;   /* m == 0: n is not a leaf */
        const float *blk = m ? rows + (size_t)KDRT__ROW_FLOATS * (n.bits >> 2) : rows;
        for (int g = 0; g < G && m; g++) {
            const int mg = (m >> (4 * g)) & 15, o = 4 * g;
            if (!mg) continue;
            const int h = (any ? leaf_group_any : leaf_group_closest)(blk, count, same_kz[g], tr + o, &qp[g], q + o,
                                                                     mg, rays + o, best_t + o, best_u + o,
                                                                     best_v + o, best_prim + o);
            if (any && h) {
                done |= h << o;
                for (int i = 0; i < 4; i++)
                    if ((h >> i) & 1) best_prim[o + i] = 0;   /* any hit: only "hit" matters */
            }
        }
        /* Next entry with a lane to resume: the F lanes, and the B lanes that enter the cell no
         * later than their best t (any hit: all of them), minus finished any-hit lanes. */
        for (;;) {
            if (sp == 0) goto finished;
            sp--;
            int resume = stack[sp].uncond | stack[sp].cond;
            if (!any) {
                int late = 0;
                for (int g = 0; g < G; g++)
                    late |= _mm_movemask_ps(_mm_cmplt_ps(_mm_loadu_ps(best_t + 4 * g), stack[sp].tmin[g])) << (4 * g);
                resume &= ~(stack[sp].cond & late);
            }
            resume &= ~done;
            if (resume) {
                m = resume;
                break;
            }
        }
        idx = stack[sp].node;
        for (int g = 0; g < G; g++) {
            TMIN[g] = stack[sp].tmin[g];
            TMAX[g] = stack[sp].tmax[g];
        }
    }
finished:
    {
        int found = 0;
        for (int i = 0; i < 4 * G; i++) {
            if (!((lanes >> i) & 1)) continue;
            if (best_prim[i] == KDRT_INVALID_ID) continue;
            found |= 1 << i;
            if (!any) {
                hits[i].t = best_t[i];
                hits[i].u = best_u[i];
                hits[i].v = best_v[i];
                hits[i].prim = best_prim[i];
            }
        }
        return found;
    }
}
#endif

static inline void set_miss(kdrt_hit *hit)
{
    hit->t = INFINITY;
    hit->u = 0.0f;
    hit->v = 0.0f;
    hit->prim = KDRT_INVALID_ID;
}

int kdrt__intersect(const kdrt_tree *tree, const kdrt_ray *ray, kdrt_hit *hit)
{
    if (traverse(tree, NULL, KDRT__TRI_DEFAULT, 0, ray, hit)) return 1;
    set_miss(hit);
    return 0;
}

int kdrt__occluded(const kdrt_tree *tree, const kdrt_ray *ray)
{
    return traverse(tree, NULL, KDRT__TRI_DEFAULT, 1, ray, NULL);
}

int kdrt__intersect_with(const kdrt_tree *tree, const kdrt__tri *tris, kdrt__tri_test test,
                         const kdrt_ray *ray, kdrt_hit *hit)
{
    if (!tris) test = KDRT__TRI_WATERTIGHT;   /* the rows hold watertight records */
    int found = test == KDRT__TRI_WALD ? traverse(tree, tris, KDRT__TRI_WALD, 0, ray, hit)
                                       : traverse(tree, tris, KDRT__TRI_WATERTIGHT, 0, ray, hit);
    if (!found) set_miss(hit);
    return found;
}

int kdrt__occluded_with(const kdrt_tree *tree, const kdrt__tri *tris, kdrt__tri_test test,
                        const kdrt_ray *ray)
{
    if (!tris) test = KDRT__TRI_WATERTIGHT;
    return test == KDRT__TRI_WALD ? traverse(tree, tris, KDRT__TRI_WALD, 1, ray, NULL)
                                  : traverse(tree, tris, KDRT__TRI_WATERTIGHT, 1, ray, NULL);
}

/* One group of four: the packet walk, or each ray alone when the walk declines (mixed direction
 * signs, stack overflow, no SSE2). Hits of the lanes missed are not written. */
static inline __attribute__((always_inline)) int group_hits(const kdrt_tree *tree, const int any,
                                                            const kdrt_ray *rays, int lanes, kdrt_hit *hits)
{
    int found = -1;
#if KDRT__LEAF4
    found = traverse_packet(tree, any, 1, rays, lanes, hits);
#endif
    if (found >= 0) return found;
    found = 0;
    for (int i = 0; i < 4; i++)
        if ((lanes >> i) & 1 && traverse(tree, NULL, KDRT__TRI_DEFAULT, any, &rays[i], any ? NULL : &hits[i]))
            found |= 1 << i;
    return found;
}

/* group_hits out of line, per query kind: the sixteen-ray walk's fallback, and the four-ray queries. */
static __attribute__((noinline)) int group_hits_closest(const kdrt_tree *tree, const kdrt_ray *rays, int lanes,
                                                        kdrt_hit *hits)
{
    return group_hits(tree, 0, rays, lanes, hits);
}

static __attribute__((noinline)) int group_hits_any(const kdrt_tree *tree, const kdrt_ray *rays, int lanes)
{
    return group_hits(tree, 1, rays, lanes, NULL);
}

/* G groups of four: walked together, or group by group when the G-group walk declines. Closest
 * hit: every lane of the mask gets its hit or a miss record. */
static inline __attribute__((always_inline)) int packet_query(const kdrt_tree *tree, const int any, const int G,
                                                              const kdrt_ray *rays, int lanes, kdrt_hit *hits)
{
    int found = -1;
#if KDRT__LEAF4
    if (G > 1) found = traverse_packet(tree, any, G, rays, lanes, hits);
#endif
    if (found < 0) {
        found = 0;
        for (int g = 0; g < G; g++) {
            const int sub = (lanes >> (4 * g)) & 15;
            if (sub)
                found |= (any ? group_hits_any(tree, rays + 4 * g, sub)
                              : group_hits_closest(tree, rays + 4 * g, sub, hits + 4 * g)) << (4 * g);
        }
    }
    if (!any)
        for (int i = 0; i < 4 * G; i++)
            if ((lanes >> i) & 1 && !((found >> i) & 1)) set_miss(&hits[i]);
    return found;
}

int kdrt__intersect4(const kdrt_tree *tree, const kdrt_ray *rays, int lanes, kdrt_hit *hits)
{
    return packet_query(tree, 0, 1, rays, lanes, hits);
}

int kdrt__occluded4(const kdrt_tree *tree, const kdrt_ray *rays, int lanes)
{
    return packet_query(tree, 1, 1, rays, lanes, NULL);
}

int kdrt__intersect16(const kdrt_tree *tree, const kdrt_ray *rays, int lanes, kdrt_hit *hits)
{
    return packet_query(tree, 0, PACKET_GROUPS, rays, lanes, hits);
}

int kdrt__occluded16(const kdrt_tree *tree, const kdrt_ray *rays, int lanes)
{
    return packet_query(tree, 1, PACKET_GROUPS, rays, lanes, NULL);
}

int kdrt__packet_walk(const kdrt_tree *tree, int any, int n, const kdrt_ray *rays, int lanes, kdrt_hit *hits)
{
#if KDRT__LEAF4
    if (n == 16) return any ? traverse_packet(tree, 1, PACKET_GROUPS, rays, lanes, NULL)
                            : traverse_packet(tree, 0, PACKET_GROUPS, rays, lanes, hits);
    return any ? traverse_packet(tree, 1, 1, rays, lanes, NULL) : traverse_packet(tree, 0, 1, rays, lanes, hits);
#else
    (void)tree, (void)any, (void)n, (void)rays, (void)lanes, (void)hits;
    return -1;
#endif
}
