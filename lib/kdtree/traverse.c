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
 * gain on dragon or dragon-1600k). */
#include "kdtree/traverse.h"

#include <float.h>
#if defined(__SSE2__)
#  include <emmintrin.h>
#endif

typedef struct stack_entry {
    uint32_t node;
    float tmin, tmax;
} stack_entry;

typedef struct ray_setup {
    kdrt__wt_ray tri_ray;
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
    const __m128 O = _mm_and_ps(_mm_loadu_ps(o), keep);       /* org[0..2], dir[0] */
    const __m128 D = _mm_and_ps(_mm_loadu_ps(d), keep);       /* dir[0..2], tnear */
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
    kdrt__wt_ray_init(&s->tri_ray, o, d);
    return 1;
}

/* Exhaustive loop over every triangle, used only if the tree is deeper than the stack. */
static int brute_force(const kdrt_tree *tree, const kdrt__tri *tris, kdrt__tri_test test, int any,
                       const kdrt__wt_ray *r, float tnear, float tfar, kdrt_hit *hit)
{
    int found = 0;
    for (uint32_t i = 0; i < tree->triangle_count; i++) {
        float t, u, v;
        if (kdrt__tri_hit(test, &tris[i], r, tnear, tfar, &t, &u, &v)) {
            if (any) return 1;
            found = 1;
            tfar = t;
            hit->t = t;
            hit->u = u;
            hit->v = v;
            hit->prim = i;
        }
    }
    return found;
}

/* The walk, instantiated per (test, any) with constant arguments. */
static inline __attribute__((always_inline)) int traverse(const kdrt_tree *tree, const kdrt__tri *tris,
                                                          const kdrt__tri_test test, const int any,
                                                          const kdrt_ray *ray, kdrt_hit *hit)
{
    ray_setup s;
    if (!ray_setup_init(&s, tree, ray)) return 0;
    const float *org = s.tri_ray.org;
    const kdrt__node *nodes = tree->nodes;
    const uint32_t *refs = tree->leaf_refs;
    stack_entry stack[KDRT__TRAVERSE_STACK];
    int sp = 0, overflow = 0;
    uint32_t idx = 0;
    float tmin = s.t0, tmax = s.t1;
    const float tnear = ray->tnear;
    float best_t = ray->tfar, best_u = 0.0f, best_v = 0.0f;
    uint32_t best_prim = KDRT_INVALID_ID;

    for (;;) {
        kdrt__node n = nodes[idx];
        uint32_t axis = n.bits & 3u;
        while (axis != KDRT__NODE_LEAF) {
            const float tsplit = (n.word.split - org[axis]) * s.inv[axis];
            const uint32_t first = n.bits >> 2, sign = s.sign[axis];
            const uint32_t near = first + sign, far = first + (sign ^ 1u);
            const float slack = s.slack[axis];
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
                        if (KDRT__LIKELY(sp < KDRT__TRAVERSE_STACK)) {
                            stack[sp].node = far;
                            stack[sp].tmin = lo > tmin ? lo : tmin;
                            stack[sp].tmax = tmax;
                            sp++;
                        } else {
                            overflow = 1; /* the brute-force pass below restores correctness */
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
        const uint32_t *leaf = refs + (n.bits >> 2);
        for (uint32_t i = 0; i < count; i++) {
            const uint32_t prim = leaf[i];
            float t, u, v;
            if (kdrt__tri_hit(test, &tris[prim], &s.tri_ray, tnear, best_t, &t, &u, &v)) {
                if (any) return 1;
                best_t = t;
                best_u = u;
                best_v = v;
                best_prim = prim;
            }
        }
        /* Next subtree whose cell the ray enters no later than best_t. The closest hit point
         * lies in some cell whose interval contains its t <= best_t, so a subtree entered after
         * best_t cannot hold it. This is the usual early exit (entries are front to back, so
         * after a hit inside this cell every entry is skipped), but it stays correct for the
         * sibling of a split plane the ray lies in, which shares the near child's interval:
         * stopping as soon as best_t <= tmax would wrongly skip it. */
        for (;;) {
            if (sp == 0) goto done;
            sp--;
            /* any hit: best_t stays tfar, and every entry starts before it (a push needs
             * tsplit - slack <= tmax <= tfar, up to rounding; an extra visit is harmless) */
            if (any || !(best_t < stack[sp].tmin)) break;
        }
        idx = stack[sp].node;
        tmin = stack[sp].tmin;
        tmax = stack[sp].tmax;
    }
done:

    if (KDRT__UNLIKELY(overflow)) {
        kdrt_hit bf;
        if (any) return brute_force(tree, tris, test, 1, &s.tri_ray, tnear, ray->tfar, &bf);
        if (brute_force(tree, tris, test, 0, &s.tri_ray, tnear, ray->tfar, &bf)) {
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

static inline void set_miss(kdrt_hit *hit)
{
    hit->t = INFINITY;
    hit->u = 0.0f;
    hit->v = 0.0f;
    hit->prim = KDRT_INVALID_ID;
}

int kdrt__intersect(const kdrt_tree *tree, const kdrt_ray *ray, kdrt_hit *hit)
{
    if (traverse(tree, tree->tris, KDRT__TRI_DEFAULT, 0, ray, hit)) return 1;
    set_miss(hit);
    return 0;
}

int kdrt__occluded(const kdrt_tree *tree, const kdrt_ray *ray)
{
    return traverse(tree, tree->tris, KDRT__TRI_DEFAULT, 1, ray, NULL);
}

int kdrt__intersect_with(const kdrt_tree *tree, const kdrt__tri *tris, kdrt__tri_test test,
                         const kdrt_ray *ray, kdrt_hit *hit)
{
    int found = test == KDRT__TRI_WALD ? traverse(tree, tris, KDRT__TRI_WALD, 0, ray, hit)
                                       : traverse(tree, tris, KDRT__TRI_WATERTIGHT, 0, ray, hit);
    if (!found) set_miss(hit);
    return found;
}

int kdrt__occluded_with(const kdrt_tree *tree, const kdrt__tri *tris, kdrt__tri_test test,
                        const kdrt_ray *ray)
{
    return test == KDRT__TRI_WALD ? traverse(tree, tris, KDRT__TRI_WALD, 1, ray, NULL)
                                  : traverse(tree, tris, KDRT__TRI_WATERTIGHT, 1, ray, NULL);
}
