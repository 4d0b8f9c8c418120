/* test_traverse.c - ray queries: the kD-tree's answers against a brute-force loop over every
 * triangle, watertightness on closed meshes, and the awkward rays (split planes, axis-parallel,
 * zero direction components, NaN, tnear > tfar, empty trees).
 *
 * Trees come from two sources: a spatial-median builder in this file (no SAH, no clipping:
 * straddling triangles referenced by both children), so traversal is tested independently of
 * the SAH builder, and kdrt_tree_build() (perfect splits) on the generated and shared meshes. */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <cmocka.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "kdrt.h"
#include "kdtree/kdtree.h"
#include "kdtree/traverse.h"
#include "kdtree/triangle.h"
#include "scene/scene.h"
#include "testutil.h"

/* ------------------------------------------------------------------------------------------ */
/* Helpers                                                                                     */
/* ------------------------------------------------------------------------------------------ */

typedef struct rng { uint64_t s; } rng;
static uint32_t rng_u32(rng *r)
{
    r->s = r->s * 6364136223846793005ull + 1442695040888963407ull;
    uint32_t x = (uint32_t)(((r->s >> 18) ^ r->s) >> 27);
    uint32_t rot = (uint32_t)(r->s >> 59);
    return (x >> rot) | (x << ((32u - rot) & 31u));
}
static float rng_float(rng *r) { return (float)(rng_u32(r) >> 8) * (1.0f / 16777216.0f); }
static float rng_range(rng *r, float lo, float hi) { return lo + (hi - lo) * rng_float(r); }

static void tri_vertices(const kdrt_scene *s, size_t i, const float *v[3])
{
    for (int k = 0; k < 3; k++) v[k] = &s->positions[3 * (size_t)s->tri_vertex[3 * i + k]];
}

/* A tree built here: nodes, refs and records owned by the test. */
typedef struct hand_tree {
    kdrt_tree tree;
    kdrt__node *nodes;
    uint32_t *refs;
    size_t node_count, node_cap, ref_count, ref_cap;
} hand_tree;

static uint32_t hand_alloc_nodes(hand_tree *h, uint32_t n)
{
    if (h->node_count + n > h->node_cap) {
        h->node_cap = (h->node_count + n) * 2;
        h->nodes = realloc(h->nodes, h->node_cap * sizeof *h->nodes);
        assert_non_null(h->nodes);
    }
    uint32_t first = (uint32_t)h->node_count;
    h->node_count += n;
    return first;
}

static void hand_push_ref(hand_tree *h, uint32_t r)
{
    if (h->ref_count == h->ref_cap) {
        h->ref_cap = h->ref_cap ? h->ref_cap * 2 : 1024;
        h->refs = realloc(h->refs, h->ref_cap * sizeof *h->refs);
        assert_non_null(h->refs);
    }
    h->refs[h->ref_count++] = r;
}

/* Spatial median split on the longest axis; a triangle goes to every child its bounding box
 * touches (closed intervals), so triangles in the split plane are in both. */
static void hand_build(hand_tree *h, uint32_t node, const uint32_t *prims, size_t n, const float lo[3],
                       const float hi[3], int depth, size_t leaf_size, float (*tb)[6])
{
    int axis = 0;
    for (int a = 1; a < 3; a++)
        if (hi[a] - lo[a] > hi[axis] - lo[axis]) axis = a;
    float split = 0.5f * (lo[axis] + hi[axis]);
    if (n <= leaf_size || depth == 0 || !(split > lo[axis] && split < hi[axis])) {
        h->nodes[node] = kdrt__make_leaf((uint32_t)h->ref_count, (uint32_t)n);
        for (size_t i = 0; i < n; i++) hand_push_ref(h, prims[i]);
        return;
    }
    uint32_t *left = malloc((n + 1) * sizeof *left), *right = malloc((n + 1) * sizeof *right);
    size_t nl = 0, nr = 0;
    for (size_t i = 0; i < n; i++) {
        const float *b = tb[prims[i]];
        if (b[axis] <= split) left[nl++] = prims[i];
        if (b[3 + axis] >= split) right[nr++] = prims[i];
    }
    uint32_t child = hand_alloc_nodes(h, 2);
    h->nodes[node] = kdrt__make_inner((uint32_t)axis, split, child);
    float mid_hi[3] = {hi[0], hi[1], hi[2]}, mid_lo[3] = {lo[0], lo[1], lo[2]};
    mid_hi[axis] = split;
    mid_lo[axis] = split;
    hand_build(h, child, left, nl, lo, mid_hi, depth - 1, leaf_size, tb);
    hand_build(h, child + 1, right, nr, mid_lo, hi, depth - 1, leaf_size, tb);
    free(left);
    free(right);
}

/* depth 0 = a single leaf holding every triangle. */
static hand_tree *hand_tree_new(kdrt_scene *scene, int depth, size_t leaf_size)
{
    hand_tree *h = calloc(1, sizeof *h);
    assert_non_null(h);
    size_t n = scene->triangle_count;
    kdrt__scene_bounds(scene, h->tree.bounds_min, h->tree.bounds_max);
    float (*tb)[6] = malloc((n + 1) * sizeof *tb);
    uint32_t *prims = malloc((n + 1) * sizeof *prims);
    for (size_t i = 0; i < n; i++) {
        const float *v[3];
        tri_vertices(scene, i, v);
        for (int a = 0; a < 3; a++) {
            tb[i][a] = fminf(v[0][a], fminf(v[1][a], v[2][a]));
            tb[i][3 + a] = fmaxf(v[0][a], fmaxf(v[1][a], v[2][a]));
        }
        prims[i] = (uint32_t)i;
    }
    uint32_t root = hand_alloc_nodes(h, 1);
    hand_build(h, root, prims, n, h->tree.bounds_min, h->tree.bounds_max, depth, leaf_size, tb);
    free(tb);
    free(prims);
    kdrt__tri *tris = NULL;
    assert_int_equal(kdrt__tris_build(scene, &tris), KDRT_OK);
    h->tree.scene = scene;
    h->tree.nodes = h->nodes;
    h->tree.node_count = (uint32_t)h->node_count;
    h->tree.leaf_refs = h->refs;
    h->tree.leaf_ref_count = (uint32_t)h->ref_count;
    h->tree.tris = tris;
    h->tree.triangle_count = (uint32_t)n;
    assert_int_equal(kdrt__leaf_rows_build(&h->tree, tris, false), KDRT_OK);
    return h;
}

static void hand_tree_free(hand_tree *h)
{
    kdrt__aligned_free((void *)h->tree.tris);
    kdrt__aligned_free((void *)h->tree.leaf_rows);
    free(h->nodes);
    free(h->refs);
    free(h);
}

static kdrt_scene *scene_from(const float *pos, uint32_t nv, const uint32_t *idx, uint32_t nt)
{
    kdrt_scene *s = NULL;
    assert_int_equal(kdrt_scene_create(&s), KDRT_OK);
    assert_int_equal(kdrt_scene_add_mesh(s, pos, nv, idx, nt, NULL, NULL, KDRT_INVALID_ID, NULL), KDRT_OK);
    return s;
}

/* Axis-aligned cube [-1, 1]^3, 12 triangles, outward winding. */
static kdrt_scene *make_cube(void)
{
    static const float p[8 * 3] = {-1, -1, -1, 1, -1, -1, 1, 1, -1, -1, 1, -1,
                                   -1, -1, 1,  1, -1, 1,  1, 1, 1,  -1, 1, 1};
    static const uint32_t f[12 * 3] = {0, 2, 1, 0, 3, 2, 4, 5, 6, 4, 6, 7, 0, 1, 5, 0, 5, 4,
                                       3, 7, 6, 3, 6, 2, 0, 4, 7, 0, 7, 3, 1, 2, 6, 1, 6, 5};
    return scene_from(p, 8, f, 12);
}

/* Icosphere of radius ~1 after `levels` subdivisions, vertices rounded to multiples of 2^-8 so
 * that many rays hit vertices and edges exactly. */
static kdrt_scene *make_icosphere(int levels)
{
    const float t = 1.6180339887f;
    float base[12][3] = {{-1, t, 0}, {1, t, 0}, {-1, -t, 0}, {1, -t, 0}, {0, -1, t}, {0, 1, t},
                         {0, -1, -t}, {0, 1, -t}, {t, 0, -1}, {t, 0, 1}, {-t, 0, -1}, {-t, 0, 1}};
    static const uint32_t f0[20][3] = {{0, 11, 5}, {0, 5, 1}, {0, 1, 7}, {0, 7, 10}, {0, 10, 11},
                                       {1, 5, 9}, {5, 11, 4}, {11, 10, 2}, {10, 7, 6}, {7, 1, 8},
                                       {3, 9, 4}, {3, 4, 2}, {3, 2, 6}, {3, 6, 8}, {3, 8, 9},
                                       {4, 9, 5}, {2, 4, 11}, {6, 2, 10}, {8, 6, 7}, {9, 8, 1}};
    size_t nv = 12, nt = 20, cap_v = 12 * 8000, cap_t = 20 * 8000;
    double (*v)[3] = malloc(cap_v * sizeof *v);
    uint32_t (*f)[3] = malloc(cap_t * sizeof *f);
    for (int i = 0; i < 12; i++)
        for (int a = 0; a < 3; a++) v[i][a] = base[i][a];
    memcpy(f, f0, sizeof f0);
    for (int l = 0; l < levels; l++) {
        /* midpoint per edge via a small open-addressing table keyed by the vertex pair */
        size_t tab_n = nt * 4 + 1;
        uint64_t *keys = calloc(tab_n, sizeof *keys);
        uint32_t *vals = calloc(tab_n, sizeof *vals);
        uint32_t (*nf)[3] = malloc(nt * 4 * sizeof *nf);
        for (size_t i = 0; i < nt; i++) {
            uint32_t m[3];
            for (int e = 0; e < 3; e++) {
                uint32_t a = f[i][e], b = f[i][(e + 1) % 3];
                uint64_t key = a < b ? ((uint64_t)a << 32 | b) + 1 : ((uint64_t)b << 32 | a) + 1;
                size_t slot = (size_t)(key * 11400714819323198485ull % tab_n);
                while (keys[slot] && keys[slot] != key) slot = (slot + 1) % tab_n;
                if (!keys[slot]) {
                    keys[slot] = key;
                    vals[slot] = (uint32_t)nv;
                    for (int c = 0; c < 3; c++) v[nv][c] = 0.5 * (v[a][c] + v[b][c]);
                    nv++;
                }
                m[e] = vals[slot];
            }
            uint32_t a = f[i][0], b = f[i][1], c = f[i][2];
            uint32_t q[4][3] = {{a, m[0], m[2]}, {m[0], b, m[1]}, {m[2], m[1], c}, {m[0], m[1], m[2]}};
            memcpy(nf[4 * i], q, sizeof q);
        }
        memcpy(f, nf, nt * 4 * sizeof *nf);
        nt *= 4;
        free(nf);
        free(keys);
        free(vals);
    }
    float *pos = malloc(nv * 3 * sizeof *pos);
    for (size_t i = 0; i < nv; i++) {
        double len = sqrt(v[i][0] * v[i][0] + v[i][1] * v[i][1] + v[i][2] * v[i][2]);
        for (int a = 0; a < 3; a++) pos[3 * i + a] = (float)(round(v[i][a] / len * 256.0) / 256.0);
    }
    kdrt_scene *s = scene_from(pos, (uint32_t)nv, &f[0][0], (uint32_t)nt);
    free(pos);
    free(v);
    free(f);
    return s;
}

/* The watertight record of scene triangle i, from the scene's vertices (not from the tree). */
static void scene_record(const kdrt_scene *s, uint32_t i, kdrt__tri *rec)
{
    const uint32_t *v = &s->tri_vertex[3 * (size_t)i];
    kdrt__tri_make_watertight(rec, &s->positions[3 * (size_t)v[0]], &s->positions[3 * (size_t)v[1]],
                              &s->positions[3 * (size_t)v[2]]);
}

/* Closest hit by testing every triangle (same triangle test as the tree). */
static int brute_closest(const kdrt_tree *tree, const kdrt_ray *ray, kdrt_hit *hit)
{
    kdrt__wt_ray r;
    kdrt__wt_ray_init(&r, ray->org, ray->dir);
    float best = ray->tfar;
    int found = 0;
    for (uint32_t i = 0; i < tree->triangle_count; i++) {
        float t, u, v;
        kdrt__tri rec;
        scene_record(tree->scene, i, &rec);
        if (kdrt__tri_hit(KDRT__TRI_DEFAULT, &rec, &r, ray->tnear, best, &t, &u, &v)) {
            best = t;
            found = 1;
            hit->t = t;
            hit->prim = i;
        }
    }
    return found;
}

/* The tree's answer agrees with brute force: both miss, or the tree's triangle is hit by this
 * ray at the tree's t and that t is the minimum up to rounding (a tie on a shared edge may
 * pick either triangle). Returns 1 when they agree. */
static int agrees(const kdrt_tree *tree, const kdrt_ray *ray, const kdrt_hit *kd, int kd_found)
{
    kdrt_hit bf = {INFINITY, 0, 0, KDRT_INVALID_ID};
    int bf_found = brute_closest(tree, ray, &bf);
    if (bf_found != kd_found) return 0;
    if (!kd_found) return kd->prim == KDRT_INVALID_ID && isinf(kd->t);
    if (kd->prim == bf.prim) return kd->t == bf.t;
    kdrt__wt_ray r;
    kdrt__wt_ray_init(&r, ray->org, ray->dir);
    float t, u, v;
    kdrt__tri rec;
    scene_record(tree->scene, kd->prim, &rec);
    if (!kdrt__tri_hit(KDRT__TRI_DEFAULT, &rec, &r, ray->tnear, ray->tfar, &t, &u, &v)) return 0;
    return t == kd->t && kd->t >= bf.t && kd->t <= bf.t + 1e-5f * fabsf(bf.t) + 1e-30f;
}

/* A query tree over scene: the library's SAH tree, or (force_hand) a median tree. */
typedef struct test_tree {
    const kdrt_tree *tree;
    kdrt_tree *built;
    hand_tree *hand;
} test_tree;

static test_tree test_tree_new(kdrt_scene *scene, int force_hand)
{
    test_tree t = {NULL, NULL, NULL};
    if (!force_hand) {
        assert_int_equal(kdrt_tree_build(scene, NULL, &t.built), KDRT_OK);
        t.tree = t.built;
        return t;
    }
    t.hand = hand_tree_new(scene, 40, 6);
    t.tree = &t.hand->tree;
    return t;
}

static void test_tree_free(test_tree *t)
{
    kdrt_tree_release(t->built);
    if (t->hand) hand_tree_free(t->hand);
}

static void box_of(const kdrt_tree *tree, float c[3], float *radius)
{
    float r2 = 0;
    for (int a = 0; a < 3; a++) {
        c[a] = 0.5f * (tree->bounds_min[a] + tree->bounds_max[a]);
        float e = tree->bounds_max[a] - tree->bounds_min[a];
        r2 += e * e;
    }
    *radius = 0.5f * sqrtf(r2);
}

enum ray_kind { RAY_RANDOM, RAY_VERTEX, RAY_EDGE_MID, RAY_EDGE_POINT, RAY_INSIDE, RAY_AXIS, RAY_ZERO_COMP,
                RAY_KIND_COUNT };

/* Ray number i of a reproducible family over the scene. */
static kdrt_ray make_ray(const kdrt_tree *tree, const kdrt_scene *scene, int kind, uint64_t seed)
{
    rng r = {seed * 0x9e3779b97f4a7c15ull + 12345u};
    rng_u32(&r);
    float c[3], rad;
    box_of(tree, c, &rad);
    float target[3], org[3];
    const float *v[3];
    size_t tri = rng_u32(&r) % scene->triangle_count;
    tri_vertices(scene, tri, v);
    int e = (int)(rng_u32(&r) % 3);
    float s = rng_float(&r);
    for (int a = 0; a < 3; a++) {
        switch (kind) {
        case RAY_VERTEX: target[a] = v[e][a]; break;
        case RAY_EDGE_MID: target[a] = 0.5f * (v[e][a] + v[(e + 1) % 3][a]); break;
        case RAY_EDGE_POINT: target[a] = v[e][a] + s * (v[(e + 1) % 3][a] - v[e][a]); break;
        default: target[a] = rng_range(&r, tree->bounds_min[a], tree->bounds_max[a]); break;
        }
    }
    /* origin: a random point on a sphere around the box, or inside the box */
    float d[3], len;
    do {
        for (int a = 0; a < 3; a++) d[a] = rng_range(&r, -1, 1);
        len = sqrtf(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
    } while (len < 0.1f || len > 1.0f);
    for (int a = 0; a < 3; a++) org[a] = kind == RAY_INSIDE ? rng_range(&r, tree->bounds_min[a], tree->bounds_max[a])
                                                            : c[a] + 2.0f * rad * d[a] / len;
    kdrt_ray ray;
    for (int a = 0; a < 3; a++) {
        ray.org[a] = org[a];
        ray.dir[a] = target[a] - org[a];
    }
    if (kind == RAY_INSIDE) for (int a = 0; a < 3; a++) ray.dir[a] = d[a];
    if (kind == RAY_AXIS) {
        /* through a vertex's coordinates along an axis, from outside the box */
        int axis = (int)(rng_u32(&r) % 3);
        float sign = (rng_u32(&r) & 1) ? 1.0f : -1.0f;
        for (int a = 0; a < 3; a++) {
            ray.org[a] = v[e][a];
            ray.dir[a] = a == axis ? sign : (sign > 0 ? 0.0f : -0.0f);
        }
        ray.org[axis] = sign > 0 ? tree->bounds_min[axis] - rad : tree->bounds_max[axis] + rad;
    }
    if (kind == RAY_ZERO_COMP) {
        int axis = (int)(rng_u32(&r) % 3);
        ray.dir[axis] = (rng_u32(&r) & 1) ? 0.0f : -0.0f;
        ray.org[axis] = target[axis];
    }
    ray.tnear = 0.0f;
    ray.tfar = INFINITY;
    if (rng_u32(&r) % 8 == 0) { /* a finite segment somewhere around the target */
        ray.tnear = rng_range(&r, 0.0f, 1.0f);
        ray.tfar = ray.tnear + rng_range(&r, 0.0f, 1.0f);
    }
    return ray;
}

/* Compare count rays of every kind; returns the number of disagreements. */
static size_t check_against_brute_force(const kdrt_tree *tree, const kdrt_scene *scene, size_t count,
                                        uint64_t seed, size_t *hits)
{
    size_t bad = 0, nhit = 0;
    long n = (long)count;
#pragma omp parallel for schedule(dynamic, 16) reduction(+ : bad, nhit)
    for (long i = 0; i < n; i++) {
        kdrt_ray ray = make_ray(tree, scene, (int)(i % RAY_KIND_COUNT), seed + (uint64_t)i);
        kdrt_hit hit;
        assert_int_equal(kdrt_tree_intersect(tree, &ray, &hit), KDRT_OK);
        int found = hit.prim != KDRT_INVALID_ID;
        nhit += (size_t)found;
        if (!agrees(tree, &ray, &hit, found)) {
            if (bad < 5) {
                kdrt_hit bf = {INFINITY, 0, 0, KDRT_INVALID_ID};
                brute_closest(tree, &ray, &bf);
                fprintf(stderr, "mismatch ray %ld kind %d: org %a %a %a dir %a %a %a [%g %g] kd prim %u t %.9g,"
                        " brute force prim %u t %.9g\n", i, (int)(i % RAY_KIND_COUNT), ray.org[0], ray.org[1],
                        ray.org[2], ray.dir[0], ray.dir[1], ray.dir[2], ray.tnear, ray.tfar, hit.prim, hit.t,
                        bf.prim, bf.t);
            }
            bad++;
        }
        int32_t occ = -1;
        assert_int_equal(kdrt_tree_occluded(tree, &ray, &occ), KDRT_OK);
        if (occ != found) bad++;
    }
    if (hits) *hits = nhit;
    return bad;
}

/* Packets (kdrt__intersect4 / kdrt__occluded4): every lane must get, bit for bit, the hit of
 * its ray alone, whatever the other lanes do. Packets of four kinds: coherent ones (one origin,
 * targets at a vertex, the midpoints and points of its triangle's edges: shared edges and
 * vertices, where ties between triangles are decided), four rays of one kind from unrelated
 * seeds (mostly mixed direction signs), random lane masks, and packets with invalid lanes (NaN,
 * zero direction, tnear > tfar). Returns the disagreements; counts the packets whose valid lanes
 * share their direction signs (the ones walked together). */
static kdrt_scene *load_shared(const char *name);

static uint64_t kdrt_test_mix(uint64_t a, uint64_t b)
{
    uint64_t z = a * 0x9e3779b97f4a7c15ull + b;
    z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ull;
    z = (z ^ (z >> 27)) * 0x94d049bb133111ebull;
    return z ^ (z >> 31);
}

/* Whether the lanes of the mask share their direction signs (-0 counts as negative). */
static int shared_signs(const kdrt_ray *rays, int n, int lanes)
{
    int signs = -1;
    for (int k = 0; k < n; k++) {
        if (!((lanes >> k) & 1)) continue;
        int sk = (signbit(rays[k].dir[0]) ? 1 : 0) | (signbit(rays[k].dir[1]) ? 2 : 0) | (signbit(rays[k].dir[2]) ? 4 : 0);
        if (signs >= 0 && sk != signs) return 0;
        signs = sk;
    }
    return 1;
}

/* Packet i of the families above into rays[4]; returns its lane mask and sets *same when the
 * valid lanes share their direction signs. */
static int make_packet(const kdrt_tree *tree, const kdrt_scene *scene, long i, uint64_t seed, kdrt_ray rays[4],
                       int *same)
{
    int family = (int)(i % 4), lanes = 15;
    rng r = {(seed + (uint64_t)i) * 0x2545f4914f6cdd1dull + 7u};
    rng_u32(&r);
    if (family == 0 || family == 3) {
        kdrt_ray base = make_ray(tree, scene, RAY_VERTEX, seed + (uint64_t)i);
        size_t tri = rng_u32(&r) % scene->triangle_count;
        const float *v[3];
        tri_vertices(scene, tri, v);
        for (int k = 0; k < 4; k++) {
            float target[3];
            for (int a = 0; a < 3; a++) {
                switch (k) {
                case 0: target[a] = v[0][a]; break;
                case 1: target[a] = 0.5f * (v[0][a] + v[1][a]); break;
                case 2: target[a] = v[1][a] + 0.25f * (v[2][a] - v[1][a]); break;
                default: target[a] = (v[0][a] + v[1][a] + v[2][a]) / 3.0f; break;
                }
            }
            rays[k] = base;
            for (int a = 0; a < 3; a++) rays[k].dir[a] = target[a] - base.org[a];
        }
    } else {
        for (int k = 0; k < 4; k++)
            rays[k] = make_ray(tree, scene, (int)((i + k) % RAY_KIND_COUNT), seed + 4 * (uint64_t)i + (uint64_t)k);
    }
    if (family == 2) lanes = 1 + (int)(rng_u32(&r) % 15);
    if (family == 3) {   /* one invalid lane in a coherent packet */
        kdrt_ray *x = &rays[rng_u32(&r) % 4];
        switch (rng_u32(&r) % 3) {
        case 0: x->dir[rng_u32(&r) % 3] = NAN; break;
        case 1: x->dir[0] = x->dir[1] = x->dir[2] = 0.0f; break;
        default: x->tnear = 2.0f; x->tfar = 1.0f; break;
        }
    }
    *same = shared_signs(rays, 4, lanes);
    return lanes;
}

/* Lanes of a packet of n rays against the rays alone: closest hit (memcmp of the hit) and any
 * hit; returns the disagreements. */
static size_t compare_lanes(const kdrt_tree *tree, const kdrt_ray *rays, int n, int lanes, const kdrt_hit *h,
                            int m, int o, long i)
{
    size_t bad = 0;
    for (int k = 0; k < n; k++) {
        if (!((lanes >> k) & 1)) continue;
        kdrt_hit h1;
        int f = kdrt__intersect(tree, &rays[k], &h1);
        if (memcmp(&h1, &h[k], sizeof h1) != 0 || f != ((m >> k) & 1)) {
            fprintf(stderr, "packet of %d, %ld, lane %d (lanes %x): alone prim %u t %.9g, in the packet prim %u t %.9g\n",
                    n, i, k, lanes, h1.prim, h1.t, h[k].prim, h[k].t);
            bad++;
        }
        if (kdrt__occluded(tree, &rays[k]) != ((o >> k) & 1)) bad++;
    }
    if ((m | o) & ~lanes) bad++;   /* no answer outside the mask */
    return bad;
}

/* Packets (kdrt__intersect4 / kdrt__occluded4, and the sixteen-ray kdrt__intersect16 /
 * kdrt__occluded16 over four consecutive packets): every lane must get, bit for bit, the hit of
 * its ray alone, whatever the other lanes do. Packets of four kinds: coherent ones (one origin,
 * targets at a vertex, the midpoints and points of its triangle's edges: shared edges and
 * vertices, where ties between triangles are decided), four rays of one kind from unrelated
 * seeds (mostly mixed direction signs), random lane masks, and packets with invalid lanes (NaN,
 * zero direction, tnear > tfar). Returns the disagreements; counts the packets of four whose
 * valid lanes share their direction signs (the ones walked together). */
static size_t check_packets(const kdrt_tree *tree, const kdrt_scene *scene, size_t count, uint64_t seed,
                            size_t *coherent, size_t *coherent16)
{
    size_t bad = 0, same = 0, same16 = 0, walked = 0, walked16 = 0;
    long n = (long)count / 4;
#pragma omp parallel for schedule(dynamic, 4) reduction(+ : bad, same, same16, walked, walked16)
    for (long i = 0; i < n; i++) {
        kdrt_ray rays[16];
        int lanes16 = 0;
        for (int g = 0; g < 4; g++) {
            int s1;
            /* the groups of a 16-ray packet: four packets of the families above, or (odd i) one
             * origin aimed at the corners, edges and centres of four consecutive triangles (in
             * scanned meshes mostly neighbours: the 16 rays then share their signs) */
            long pi = 4 * i + g;
            int lanes = make_packet(tree, scene, i % 2 ? 4 * i : pi, seed, rays + 4 * g, &s1);
            if (i % 2) {
                const float *v[3];
                tri_vertices(scene, (size_t)(pi % (long)scene->triangle_count), v);
                for (int k = 0; k < 4; k++)
                    for (int a = 0; a < 3; a++)
                        rays[4 * g + k].dir[a] = (k < 3 ? v[k][a] : (v[0][a] + v[1][a] + v[2][a]) / 3.0f) - rays[4 * g].org[a];
                /* 16-wide packets with empty groups, partial groups and invalid lanes too */
                uint64_t z = kdrt_test_mix(seed, (uint64_t)pi);
                if (z % 5 == 0) lanes = 0;
                else if (z % 5 == 1) lanes = 1 + (int)((z >> 8) % 15);
                else if (z % 5 == 2) rays[4 * g + (int)((z >> 8) % 4)].tnear = INFINITY;
            }
            same += (size_t)s1;
            lanes16 |= lanes << (4 * g);
            kdrt_hit h4[4];
            memset(h4, 0xa5, sizeof h4);
            int m = kdrt__intersect4(tree, rays + 4 * g, lanes, h4);
            int o = kdrt__occluded4(tree, rays + 4 * g, lanes);
            bad += compare_lanes(tree, rays + 4 * g, 4, lanes, h4, m, o, pi);
            /* rays that share their signs must be walked as a packet (the fallback is exact too,
             * so only this shows that the packet walk ran) */
            if (shared_signs(rays + 4 * g, 4, lanes) && !(i % 2 == 0 && pi % 4 == 3)) {
                kdrt_hit hw[4];
                if (kdrt__packet_walk(tree, 0, 4, rays + 4 * g, lanes, hw) < 0 ||
                    kdrt__packet_walk(tree, 1, 4, rays + 4 * g, lanes, NULL) < 0)
                    bad++;
                walked++;
            }
        }
        const int mixed = !shared_signs(rays, 16, lanes16);
        same16 += (size_t)!mixed;
        if (!mixed && lanes16) {
            kdrt_hit hw[16];
            if (kdrt__packet_walk(tree, 0, 16, rays, lanes16, hw) < 0 || kdrt__packet_walk(tree, 1, 16, rays, lanes16, NULL) < 0)
                bad++;
            walked16++;
        }
        kdrt_hit h16[16];
        memset(h16, 0xa5, sizeof h16);
        int m = kdrt__intersect16(tree, rays, lanes16, h16);
        int o = kdrt__occluded16(tree, rays, lanes16);
        bad += compare_lanes(tree, rays, 16, lanes16, h16, m, o, i);
    }
    *coherent = same;
    *coherent16 = same16;
    print_message("  walked as packets (checked): %zu of 4, %zu of 16\n", walked, walked16);
    return bad;
}

static void test_packets(void **state)
{
    (void)state;
    kdrt_scene *ico = make_icosphere(4);
    test_tree ti = test_tree_new(ico, 0);
    size_t coherent = 0, coherent16 = 0, bad = check_packets(ti.tree, ico, 20000, 5, &coherent, &coherent16);
    print_message("icosphere: 20000 packets of 4, %zu with shared signs; 5000 of 16, %zu; %zu disagreements\n",
                  coherent, coherent16, bad);
    assert_int_equal(bad, 0);
    assert_true(coherent > 20000 / 4 && coherent16 > 5000 / 8);
    test_tree_free(&ti);
    kdrt_scene_release(ico);
    const char *names[] = {"stanford-bunny.obj", "dragon.obj", "sibenik/sibenik.obj", "cornell-box/CornellBox-Original.obj"};
    for (size_t i = 0; i < sizeof names / sizeof names[0]; i++) {
        kdrt_scene *s = load_shared(names[i]);
        if (!s) continue;
        test_tree tt = test_tree_new(s, 0);
        bad = check_packets(tt.tree, s, 20000, 77u * i, &coherent, &coherent16);
        print_message("%s: 20000 packets of 4, %zu with shared signs; 5000 of 16, %zu; %zu disagreements\n",
                      names[i], coherent, coherent16, bad);
        assert_int_equal(bad, 0);
        assert_true(coherent > 20000 / 4 && coherent16 > 5000 / 8);
        test_tree_free(&tt);
        kdrt_scene_release(s);
    }
}

/* ------------------------------------------------------------------------------------------ */
/* Watertightness                                                                              */
/* ------------------------------------------------------------------------------------------ */

typedef struct edge_rec { uint32_t a, b, face; } edge_rec;
static int edge_cmp(const void *x, const void *y)
{
    const edge_rec *p = x, *q = y;
    if (p->a != q->a) return p->a < q->a ? -1 : 1;
    if (p->b != q->b) return p->b < q->b ? -1 : 1;
    return 0;
}

static void face_normal(const kdrt_scene *s, size_t f, double n[3])
{
    const float *v[3];
    tri_vertices(s, f, v);
    double e1[3], e2[3];
    for (int a = 0; a < 3; a++) {
        e1[a] = (double)v[1][a] - v[0][a];
        e2[a] = (double)v[2][a] - v[0][a];
    }
    n[0] = e1[1] * e2[2] - e1[2] * e2[1];
    n[1] = e1[2] * e2[0] - e1[0] * e2[2];
    n[2] = e1[0] * e2[1] - e1[1] * e2[0];
    double len = sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2]);
    for (int a = 0; a < 3; a++) n[a] = len > 0 ? n[a] / len : 0;
}

typedef struct leak_report { size_t rays, leaks, skipped; } leak_report;

/* Rays from outside aimed exactly at vertices, edge midpoints and points along shared edges of
 * a closed mesh. The approach direction n has a positive dot product with every incident face's
 * normal, so the surface is locally a height field over the plane orthogonal to n and the ray
 * must cross it at the target (or hit something nearer). A leak is a miss or a first hit
 * beyond the target's t = 1. */
static leak_report count_leaks(const kdrt_tree *tree, const kdrt__tri *tris, kdrt__tri_test test,
                               const kdrt_scene *s, size_t max_rays, uint64_t seed)
{
    size_t nt = s->triangle_count, nv = s->vertex_count;
    double (*fn)[3] = malloc(nt * sizeof *fn);
    double (*vn)[3] = calloc(nv, sizeof *vn);
    double *vmin = malloc(nv * sizeof *vmin);
    edge_rec *edges = malloc(3 * nt * sizeof *edges);
    for (size_t f = 0; f < nt; f++) {
        face_normal(s, f, fn[f]);
        for (int k = 0; k < 3; k++) {
            uint32_t a = s->tri_vertex[3 * f + k], b = s->tri_vertex[3 * f + (k + 1) % 3];
            for (int c = 0; c < 3; c++) vn[a][c] += fn[f][c];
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
            uint32_t a = s->tri_vertex[3 * f + k];
            double d = vn[a][0] * fn[f][0] + vn[a][1] * fn[f][1] + vn[a][2] * fn[f][2];
            if (d < vmin[a]) vmin[a] = d;
        }
    qsort(edges, 3 * nt, sizeof *edges, edge_cmp);
    float c[3], rad;
    box_of(tree, c, &rad);
    leak_report rep = {0, 0, 0};
    rng r = {seed};
    for (size_t i = 0; i < max_rays; i++) {
        float target[3];
        double n[3];
        int ok = 0;
        if (i % 3 == 0) { /* a vertex */
            uint32_t vtx = rng_u32(&r) % (uint32_t)nv;
            if (vmin[vtx] > 0.05) {
                for (int a = 0; a < 3; a++) {
                    target[a] = s->positions[3 * vtx + a];
                    n[a] = vn[vtx][a];
                }
                ok = 1;
            }
        } else { /* a shared edge: its midpoint or a random point on it */
            size_t e = rng_u32(&r) % (uint32_t)(3 * nt);
            while (e > 0 && edge_cmp(&edges[e - 1], &edges[e]) == 0) e--;
            if (e + 1 < 3 * nt && edge_cmp(&edges[e], &edges[e + 1]) == 0 &&
                (e + 2 >= 3 * nt || edge_cmp(&edges[e], &edges[e + 2]) != 0)) {
                const double *n1 = fn[edges[e].face], *n2 = fn[edges[e + 1].face];
                double len = 0;
                for (int a = 0; a < 3; a++) {
                    n[a] = n1[a] + n2[a];
                    len += n[a] * n[a];
                }
                len = sqrt(len);
                if (len > 0) {
                    for (int a = 0; a < 3; a++) n[a] /= len;
                    double d1 = n[0] * n1[0] + n[1] * n1[1] + n[2] * n1[2];
                    double d2 = n[0] * n2[0] + n[1] * n2[1] + n[2] * n2[2];
                    if (d1 > 0.05 && d2 > 0.05) {
                        float sp = (i % 3 == 1) ? 0.5f : rng_float(&r);
                        const float *pa = &s->positions[3 * edges[e].a], *pb = &s->positions[3 * edges[e].b];
                        for (int a = 0; a < 3; a++) target[a] = pa[a] + sp * (pb[a] - pa[a]);
                        ok = 1;
                    }
                }
            }
        }
        if (!ok) {
            rep.skipped++;
            continue;
        }
        float dist = rad * rng_range(&r, 0.01f, 1.0f);
        kdrt_ray ray;
        for (int a = 0; a < 3; a++) {
            ray.org[a] = target[a] + (float)(dist * n[a]);
            ray.dir[a] = target[a] - ray.org[a];
        }
        ray.tnear = 0.0f;
        ray.tfar = INFINITY;
        kdrt_hit hit;
        int found = kdrt__intersect_with(tree, tris, test, &ray, &hit);
        rep.rays++;
        if (!found || hit.t > 1.0f + 1e-5f) rep.leaks++;
    }
    free(fn);
    free(vn);
    free(vmin);
    free(edges);
    return rep;
}

static void check_watertight(kdrt_scene *scene, const kdrt_tree *tree, const char *name, size_t rays)
{
    leak_report wt = count_leaks(tree, NULL, KDRT__TRI_DEFAULT, scene, rays, 77);   /* NULL: the tree's own rows */
    kdrt__tri *wald = NULL;
    assert_int_equal(kdrt__tris_build_as(scene, KDRT__TRI_WALD, &wald), KDRT_OK);
    leak_report wd = count_leaks(tree, wald, KDRT__TRI_WALD, scene, rays, 77);
    kdrt__aligned_free(wald);
    print_message("%s: watertight test %zu leaks of %zu rays (%zu targets skipped); "
                  "Wald projection test %zu leaks\n", name, wt.leaks, wt.rays, wt.skipped, wd.leaks);
    assert_true(wt.rays > rays / 2);
    assert_int_equal(wt.leaks, 0);
}

/* ------------------------------------------------------------------------------------------ */
/* Tests                                                                                       */
/* ------------------------------------------------------------------------------------------ */

static void test_single_leaf_and_median_trees(void **state)
{
    (void)state;
    kdrt_scene *scene = make_icosphere(3);
    for (int depth = 0; depth <= 12; depth += 4) {
        hand_tree *h = hand_tree_new(scene, depth, 4);
        size_t hits = 0;
        assert_int_equal(check_against_brute_force(&h->tree, scene, 4000, 1000u * (uint64_t)depth, &hits), 0);
        assert_true(hits > 1000);
        hand_tree_free(h);
    }
    kdrt_scene_release(scene);
}

/* Two-level tree by hand: root split at x = 0 with triangles on both sides and in the plane. */
static void test_split_plane_rays(void **state)
{
    (void)state;
    static const float p[] = {
        -2, -1, -1, -1, 1, -1, -2, 1, 1,   /* left of x = 0 */
        1, -1, -1, 2, 1, -1, 1, 1, 1,      /* right */
        0, -1, -1, 0, 1, -1, 0, 0, 1,      /* in the plane x = 0 */
        -1, 0, 2, 1, 0, 2, 0, 1, 2,        /* straddling, at z = 2 */
    };
    static const uint32_t f[] = {0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11};
    kdrt_scene *scene = scene_from(p, 12, f, 4);
    kdrt__node nodes[3] = {kdrt__make_inner(0, 0.0f, 1), kdrt__make_leaf(0, 3), kdrt__make_leaf(3, 3)};
    uint32_t refs[6] = {0, 2, 3, 1, 2, 3};
    kdrt_tree tree;
    memset(&tree, 0, sizeof tree);
    kdrt__scene_bounds(scene, tree.bounds_min, tree.bounds_max);
    tree.scene = scene;
    tree.nodes = nodes;
    tree.node_count = 3;
    tree.leaf_refs = refs;
    tree.leaf_ref_count = 6;
    tree.triangle_count = 4;
    kdrt__tri *tris = NULL;
    assert_int_equal(kdrt__tris_build(scene, &tris), KDRT_OK);
    tree.tris = tris;
    assert_int_equal(kdrt__leaf_rows_build(&tree, tris, true), KDRT_OK);

    /* in the split plane, along -y then +y: the straddling triangle at z = 2 is on the plane */
    kdrt_ray ray = {{0.0f, 5.0f, 2.0f}, 0.0f, {0.0f, -1.0f, 0.0f}, INFINITY};
    kdrt_hit hit;
    assert_int_equal(kdrt_tree_intersect(&tree, &ray, &hit), KDRT_OK);
    /* ray lies in the plane of triangle 3 (z = 2): the watertight test treats it as a miss */
    assert_true(agrees(&tree, &ray, &hit, hit.prim != KDRT_INVALID_ID));
    /* in the split plane x = 0 along +z: passes through the straddling triangle's plane */
    kdrt_ray up = {{0.0f, 0.5f, -5.0f}, 0.0f, {-0.0f, 0.0f, 1.0f}, INFINITY};
    assert_int_equal(kdrt_tree_intersect(&tree, &up, &hit), KDRT_OK);
    assert_int_equal(hit.prim, 3);
    assert_true(fabsf(hit.t - 7.0f) < 1e-5f);
    up.dir[0] = 0.0f;
    assert_int_equal(kdrt_tree_intersect(&tree, &up, &hit), KDRT_OK);
    assert_int_equal(hit.prim, 3);
    /* along -x through the plane triangle and both sides: nearest is the right one at x = 1..2 */
    kdrt_ray across = {{5.0f, 0.0f, -0.5f}, 0.0f, {-1.0f, 0.0f, 0.0f}, INFINITY};
    assert_int_equal(kdrt_tree_intersect(&tree, &across, &hit), KDRT_OK);
    assert_true(agrees(&tree, &across, &hit, hit.prim != KDRT_INVALID_ID));
    assert_int_equal(hit.prim, 1);
    across.tnear = 4.5f; /* past the right triangle: the one in the split plane */
    assert_int_equal(kdrt_tree_intersect(&tree, &across, &hit), KDRT_OK);
    assert_int_equal(hit.prim, 2);
    assert_true(fabsf(hit.t - 5.0f) < 1e-6f);
    /* grid of rays in and around the plane, every direction sign combination */
    rng r = {5};
    for (int i = 0; i < 20000; i++) {
        kdrt_ray q;
        for (int a = 0; a < 3; a++) {
            q.org[a] = rng_range(&r, -3, 3);
            q.dir[a] = rng_range(&r, -1, 1);
        }
        if (i % 2 == 0) {
            q.org[0] = 0.0f;
            q.dir[0] = (i % 4 == 0) ? 0.0f : -0.0f;
        }
        if (i % 3 == 0) q.dir[1 + i % 2] = 0.0f;
        q.tnear = 0.0f;
        q.tfar = INFINITY;
        assert_int_equal(kdrt_tree_intersect(&tree, &q, &hit), KDRT_OK);
        assert_true(agrees(&tree, &q, &hit, hit.prim != KDRT_INVALID_ID));
    }
    kdrt__aligned_free(tris);
    kdrt__aligned_free((void *)tree.leaf_rows);
    kdrt_scene_release(scene);
}

/* A hand-built chain deeper than the traversal stack: every level pushes its far child, so
 * entries beyond KDRT__TRAVERSE_STACK are dropped and the brute-force fallback must still find
 * the only triangle, which sits in one of the dropped leaves. */
static void test_stack_overflow_fallback(void **state)
{
    (void)state;
    enum { D = KDRT__TRAVERSE_STACK + 6 };
    static const float p[] = {3.5f, -1, -1, 3.5f, 1, -1, 3.5f, 0, 1};
    static const uint32_t f[] = {0, 1, 2};
    kdrt_scene *scene = scene_from(p, 3, f, 1);
    kdrt__node nodes[2 * D + 2];
    uint32_t ref = 0;
    /* inner node k at 2k splits x at D - k; its left child is the next level, its right child
     * (2k + 3) a leaf for x in [D - k, D - k + 1]; only the leaf of [3, 4] holds the triangle */
    nodes[1] = kdrt__make_leaf(0, 0);
    for (uint32_t k = 0; k < D; k++) {
        nodes[2 * k] = kdrt__make_inner(0, (float)(D - k), 2 * k + 2);
        nodes[2 * k + 3] = kdrt__make_leaf(0, D - k == 3 ? 1u : 0u);
    }
    nodes[2 * D] = kdrt__make_leaf(0, 0);
    kdrt_tree tree;
    memset(&tree, 0, sizeof tree);
    tree.scene = scene;
    tree.bounds_min[0] = 0, tree.bounds_min[1] = -1, tree.bounds_min[2] = -1;
    tree.bounds_max[0] = D + 1, tree.bounds_max[1] = 1, tree.bounds_max[2] = 1;
    tree.nodes = nodes;
    tree.node_count = 2 * D + 2;
    tree.leaf_refs = &ref;
    tree.leaf_ref_count = 1;
    tree.triangle_count = 1;
    kdrt__tri *tris = NULL;
    assert_int_equal(kdrt__tris_build(scene, &tris), KDRT_OK);
    tree.tris = tris;
    assert_int_equal(kdrt__leaf_rows_build(&tree, tris, true), KDRT_OK);
    kdrt_ray ray = {{0.5f, 0.0f, 0.0f}, 0.0f, {1.0f, 0.0f, 0.0f}, INFINITY};
    kdrt_hit hit;
    int32_t occ = 0;
    assert_int_equal(kdrt_tree_intersect(&tree, &ray, &hit), KDRT_OK);
    assert_int_equal(hit.prim, 0);
    assert_true(hit.t == 3.0f);
    assert_int_equal(kdrt_tree_occluded(&tree, &ray, &occ), KDRT_OK);
    assert_int_equal(occ, 1);
    ray.tfar = 2.5f;
    assert_int_equal(kdrt_tree_intersect(&tree, &ray, &hit), KDRT_OK);
    assert_int_equal(hit.prim, KDRT_INVALID_ID);
    assert_int_equal(kdrt_tree_occluded(&tree, &ray, &occ), KDRT_OK);
    assert_int_equal(occ, 0);
    kdrt__aligned_free(tris);
    kdrt__aligned_free((void *)tree.leaf_rows);
    kdrt_scene_release(scene);
}

static void test_degenerate_rays(void **state)
{
    (void)state;
    kdrt_scene *scene = make_cube();
    hand_tree *h = hand_tree_new(scene, 4, 1);
    const kdrt_tree *tree = &h->tree;
    kdrt_hit hit;
    int32_t occ;
    const float nan = NAN;
    kdrt_ray good = {{0.25f, 0.25f, 5.0f}, 0.0f, {0.0f, 0.0f, -1.0f}, INFINITY};
    assert_int_equal(kdrt_tree_intersect(tree, &good, &hit), KDRT_OK);
    assert_true(hit.prim != KDRT_INVALID_ID);
    assert_true(hit.t == 4.0f);
    assert_true(fabsf(1.0f - hit.u - hit.v) <= 1.0f && hit.u >= 0 && hit.v >= 0);
    kdrt_ray bad[8];
    for (int i = 0; i < 8; i++) bad[i] = good;
    bad[0].org[0] = nan;
    bad[1].dir[2] = nan;
    bad[2].tnear = nan;
    bad[3].tfar = nan;
    bad[4].dir[2] = 0.0f;              /* zero direction */
    bad[5].tnear = 3.0f, bad[5].tfar = 2.0f; /* tnear > tfar */
    bad[6].org[1] = INFINITY;
    bad[7].dir[0] = -INFINITY;
    for (int i = 0; i < 8; i++) {
        hit.prim = 7;
        assert_int_equal(kdrt_tree_intersect(tree, &bad[i], &hit), KDRT_OK);
        assert_int_equal(hit.prim, KDRT_INVALID_ID);
        assert_true(isinf(hit.t));
        occ = 7;
        assert_int_equal(kdrt_tree_occluded(tree, &bad[i], &occ), KDRT_OK);
        assert_int_equal(occ, 0);
    }
    /* segment ending just before / exactly at the face */
    kdrt_ray seg = good;
    seg.tfar = 3.999f;
    assert_int_equal(kdrt_tree_intersect(tree, &seg, &hit), KDRT_OK);
    assert_int_equal(hit.prim, KDRT_INVALID_ID);
    assert_int_equal(kdrt_tree_occluded(tree, &seg, &occ), KDRT_OK);
    assert_int_equal(occ, 0);
    seg.tfar = 4.0f;
    assert_int_equal(kdrt_tree_intersect(tree, &seg, &hit), KDRT_OK);
    assert_true(hit.prim != KDRT_INVALID_ID);
    /* from inside the cube: hits the far face, in every axis direction and both signs */
    for (int a = 0; a < 3; a++)
        for (int sgn = -1; sgn <= 1; sgn += 2) {
            kdrt_ray in = {{0.1f, -0.2f, 0.3f}, 0.0f, {0, 0, 0}, INFINITY};
            in.dir[a] = (float)sgn;
            assert_int_equal(kdrt_tree_intersect(tree, &in, &hit), KDRT_OK);
            assert_true(hit.prim != KDRT_INVALID_ID);
            assert_true(fabsf(hit.t - (1.0f - (float)sgn * in.org[a])) < 1e-6f);
        }
    /* along a face's plane (z = 1) and along a cube edge (y = 1, z = 1): never hang, agree with
     * brute force */
    kdrt_ray graze = {{-5.0f, 0.0f, 1.0f}, 0.0f, {1.0f, 0.0f, 0.0f}, INFINITY};
    assert_int_equal(kdrt_tree_intersect(tree, &graze, &hit), KDRT_OK);
    assert_true(agrees(tree, &graze, &hit, hit.prim != KDRT_INVALID_ID));
    graze.org[1] = 1.0f;
    assert_int_equal(kdrt_tree_intersect(tree, &graze, &hit), KDRT_OK);
    assert_true(agrees(tree, &graze, &hit, hit.prim != KDRT_INVALID_ID));
    /* aimed exactly at a corner and at an edge: must hit */
    kdrt_ray corner = {{3.0f, 4.0f, 5.0f}, 0.0f, {-2.0f, -3.0f, -4.0f}, INFINITY};
    assert_int_equal(kdrt_tree_intersect(tree, &corner, &hit), KDRT_OK);
    assert_true(hit.prim != KDRT_INVALID_ID && hit.t <= 1.0f);
    kdrt_ray edge = {{3.0f, 0.5f, 3.0f}, 0.0f, {-2.0f, 0.0f, -2.0f}, INFINITY};
    assert_int_equal(kdrt_tree_intersect(tree, &edge, &hit), KDRT_OK);
    assert_true(hit.prim != KDRT_INVALID_ID && hit.t <= 1.0f);
    hand_tree_free(h);
    kdrt_scene_release(scene);
}

static void test_arguments_and_empty_tree(void **state)
{
    (void)state;
    kdrt_ray ray = {{0, 0, 5}, 0, {0, 0, -1}, INFINITY};
    kdrt_hit hit;
    int32_t occ;
    kdrt_scene *scene = NULL;
    assert_int_equal(kdrt_scene_create(&scene), KDRT_OK);
    kdrt_tree empty;
    memset(&empty, 0, sizeof empty);
    kdrt__node leaf = kdrt__make_leaf(0, 0);
    empty.scene = scene;
    empty.nodes = &leaf;
    empty.node_count = 1;
    assert_int_equal(kdrt_tree_intersect(NULL, &ray, &hit), KDRT_ERR_INVALID_ARGUMENT);
    assert_true(strstr(kdrt_last_error(), "tree") != NULL);
    assert_int_equal(kdrt_tree_intersect(&empty, NULL, &hit), KDRT_ERR_INVALID_ARGUMENT);
    assert_int_equal(kdrt_tree_intersect(&empty, &ray, NULL), KDRT_ERR_INVALID_ARGUMENT);
    assert_int_equal(kdrt_tree_occluded(&empty, &ray, NULL), KDRT_ERR_INVALID_ARGUMENT);
    assert_int_equal(kdrt_tree_occluded(NULL, &ray, &occ), KDRT_ERR_INVALID_ARGUMENT);
    assert_int_equal(kdrt_tree_intersect(&empty, &ray, &hit), KDRT_OK);
    assert_int_equal(hit.prim, KDRT_INVALID_ID);
    assert_int_equal(kdrt_tree_occluded(&empty, &ray, &occ), KDRT_OK);
    assert_int_equal(occ, 0);

    kdrt_ray_batch b = {1, ray.org, ray.dir, NULL, NULL, 0.0f, INFINITY};
    float t = 0;
    uint8_t o = 9;
    assert_int_equal(kdrt_tree_intersect_batch(NULL, &b, &t, NULL, NULL, NULL, 1), KDRT_ERR_INVALID_ARGUMENT);
    assert_int_equal(kdrt_tree_intersect_batch(&empty, NULL, &t, NULL, NULL, NULL, 1), KDRT_ERR_INVALID_ARGUMENT);
    assert_int_equal(kdrt_tree_intersect_batch(&empty, &b, &t, NULL, NULL, NULL, -1), KDRT_ERR_INVALID_ARGUMENT);
    assert_int_equal(kdrt_tree_occluded_batch(&empty, &b, &o, -2), KDRT_ERR_INVALID_ARGUMENT);
    kdrt_ray_batch nulls = {3, NULL, ray.dir, NULL, NULL, 0.0f, INFINITY};
    assert_int_equal(kdrt_tree_intersect_batch(&empty, &nulls, &t, NULL, NULL, NULL, 1), KDRT_ERR_INVALID_ARGUMENT);
    assert_true(strstr(kdrt_last_error(), "org") != NULL);
    assert_int_equal(kdrt_tree_intersect_batch(&empty, &b, &t, NULL, NULL, NULL, 0), KDRT_OK);
    assert_true(isinf(t));
    assert_int_equal(kdrt_tree_occluded_batch(&empty, &b, &o, 0), KDRT_OK);
    assert_int_equal(o, 0);
    kdrt_ray_batch none = {0, NULL, NULL, NULL, NULL, 0.0f, INFINITY};
    assert_int_equal(kdrt_tree_intersect_batch(&empty, &none, NULL, NULL, NULL, NULL, 2), KDRT_OK);
    assert_int_equal(kdrt_tree_occluded_batch(&empty, &none, NULL, 2), KDRT_OK);
    /* no nodes at all */
    empty.node_count = 0;
    assert_int_equal(kdrt_tree_intersect(&empty, &ray, &hit), KDRT_OK);
    assert_int_equal(hit.prim, KDRT_INVALID_ID);
    kdrt_tree *built = NULL;
    assert_int_equal(kdrt_tree_build(scene, NULL, &built), KDRT_OK);
    assert_int_equal(kdrt_tree_intersect(built, &ray, &hit), KDRT_OK);
    assert_int_equal(hit.prim, KDRT_INVALID_ID);
    assert_int_equal(kdrt_tree_occluded(built, &ray, &occ), KDRT_OK);
    assert_int_equal(occ, 0);
    kdrt_tree_release(built);
    kdrt_scene_release(scene);
}

/* Batches give the single-ray answers for any thread count; NULL outputs are skipped. */
static void test_batches(void **state)
{
    (void)state;
    kdrt_scene *scene = make_icosphere(4);
    test_tree tt = test_tree_new(scene, 0);
    const kdrt_tree *tree = tt.tree;
    enum { N = 5001 };   /* not a multiple of 4: a batch ends in a partial packet */
    float *org = malloc(N * 3 * sizeof *org), *dir = malloc(N * 3 * sizeof *dir);
    float *tn = malloc(N * sizeof *tn), *tf = malloc(N * sizeof *tf);
    for (int i = 0; i < N; i++) {
        kdrt_ray r = make_ray(tree, scene, i % RAY_KIND_COUNT, 999u + (uint64_t)i);
        memcpy(&org[3 * i], r.org, sizeof r.org);
        memcpy(&dir[3 * i], r.dir, sizeof r.dir);
        tn[i] = r.tnear;
        tf[i] = r.tfar;
    }
    kdrt_ray_batch b = {N, org, dir, tn, tf, 0.0f, 0.0f};
    float *t[3], *u[3], *v[3];
    uint32_t *prim[3];
    uint8_t *occ[3];
    for (int k = 0; k < 3; k++) {
        t[k] = malloc(N * sizeof(float));
        u[k] = malloc(N * sizeof(float));
        v[k] = malloc(N * sizeof(float));
        prim[k] = malloc(N * sizeof(uint32_t));
        occ[k] = malloc(N);
        assert_int_equal(kdrt_tree_intersect_batch(tree, &b, t[k], prim[k], u[k], v[k], k), KDRT_OK);
        assert_int_equal(kdrt_tree_occluded_batch(tree, &b, occ[k], k), KDRT_OK);
    }
    assert_int_equal(kdrt_tree_intersect_batch(tree, &b, NULL, prim[0], NULL, NULL, 2), KDRT_OK);
    for (int i = 0; i < N; i++) {
        kdrt_ray r;
        memcpy(r.org, &org[3 * i], sizeof r.org);
        memcpy(r.dir, &dir[3 * i], sizeof r.dir);
        r.tnear = tn[i];
        r.tfar = tf[i];
        kdrt_hit h;
        int32_t o;
        assert_int_equal(kdrt_tree_intersect(tree, &r, &h), KDRT_OK);
        assert_int_equal(kdrt_tree_occluded(tree, &r, &o), KDRT_OK);
        for (int k = 0; k < 3; k++) {
            assert_true(t[k][i] == h.t);
            assert_int_equal(prim[k][i], h.prim);
            assert_true(u[k][i] == h.u && v[k][i] == h.v);
            assert_int_equal(occ[k][i], o);
        }
        assert_int_equal(o, h.prim != KDRT_INVALID_ID);
    }
    /* shared tnear/tfar */
    b.tnear = NULL;
    b.tfar = NULL;
    b.tnear_all = 0.0f;
    b.tfar_all = 1.0f;
    assert_int_equal(kdrt_tree_intersect_batch(tree, &b, t[0], prim[0], NULL, NULL, 2), KDRT_OK);
    for (int i = 0; i < N; i++) assert_true(prim[0][i] == KDRT_INVALID_ID || t[0][i] <= 1.0f);
    for (int k = 0; k < 3; k++) {
        free(t[k]);
        free(u[k]);
        free(v[k]);
        free(prim[k]);
        free(occ[k]);
    }
    free(org);
    free(dir);
    free(tn);
    free(tf);
    test_tree_free(&tt);
    kdrt_scene_release(scene);
}

static void test_watertight_generated(void **state)
{
    (void)state;
    kdrt_scene *cube = make_cube();
    test_tree tc = test_tree_new(cube, 0);
    check_watertight(cube, tc.tree, "cube", 20000);
    test_tree_free(&tc);
    kdrt_scene_release(cube);
    kdrt_scene *ico = make_icosphere(5);
    test_tree ti = test_tree_new(ico, 0);
    check_watertight(ico, ti.tree, "icosphere (20480 triangles, 2^-8 grid)", 30000);
    test_tree_free(&ti);
    kdrt_scene_release(ico);
}

static kdrt_scene *load_shared(const char *name)
{
    char buf[4096];
    const char *path = kdrt_test_scene_path(name, buf, sizeof buf);
    if (!path) return NULL;
    kdrt_scene *s = NULL;
    kdrt_status st = kdrt_scene_load(path, NULL, &s);
    if (st != KDRT_OK) fprintf(stderr, "%s: %s\n", path, kdrt_last_error());
    assert_int_equal(st, KDRT_OK);
    return s;
}

static void test_watertight_closed_meshes(void **state)
{
    (void)state;
    const char *names[] = {"dragon.obj", "armadillo.obj"};
    int done = 0;
    for (int i = 0; i < 2; i++) {
        kdrt_scene *s = load_shared(names[i]);
        if (!s) continue;
        test_tree tt = test_tree_new(s, 0);
        check_watertight(s, tt.tree, names[i], 20000);
        test_tree_free(&tt);
        kdrt_scene_release(s);
        done++;
    }
    if (!done) skip();
}

/* Every shared mesh: random rays and rays aimed at vertices and edges, against brute force.
 * The ray count is scaled so that each mesh costs about 1e8 brute-force triangle tests. */
static void test_shared_meshes_against_brute_force(void **state)
{
    (void)state;
    const char *names[] = {"stanford-bunny.obj", "armadillo.obj", "dragon.obj", "happy-buddha.obj",
                           "teapot.obj", "suzanne.obj", "cow.obj", "spot/spot_triangulated.obj",
                           "spot/spot_quadrangulated.obj", "cornell-box/CornellBox-Original.obj",
                           "cornell-box/CornellBox-Water.obj", "sibenik/sibenik.obj",
                           "sponza-dabrovic.obj.gz", "dragon-400k.obj.gz"};
    int done = 0;
    const char *only = getenv("KDRT_TEST_MESH"); /* debugging: one mesh */
    for (size_t i = 0; i < sizeof names / sizeof names[0]; i++) {
        if (only && strcmp(only, names[i]) != 0) continue;
        kdrt_scene *s = load_shared(names[i]);
        if (!s) continue;
        size_t rays = (size_t)(1e8 / (double)s->triangle_count);
        if (rays > 20000) rays = 20000;
        test_tree tt = test_tree_new(s, 0);
        size_t hits = 0;
        size_t bad = check_against_brute_force(tt.tree, s, rays, 31u * i, &hits);
        print_message("%s: %zu triangles, %zu rays, %zu hits, %zu disagreements\n", names[i],
                      s->triangle_count, rays, hits, bad);
        assert_int_equal(bad, 0);
        assert_true(hits > rays / 4);
        test_tree_free(&tt);
        kdrt_scene_release(s);
        done++;
    }
    if (!done) skip();
}

/* Exact-ish distance to the plane of triangle f in double (Cramer's rule on the promoted
 * float vertices, independent of lib/kdtree/triangle.h); also returns |cos| of the angle between
 * the ray and the normal, to leave out grazing hits where t itself is ill-conditioned. */
static double ref_plane_t(const kdrt_scene *s, size_t f, const kdrt_ray *ray, double *cosine)
{
    const float *v[3];
    tri_vertices(s, f, v);
    double e1[3], e2[3], w[3], n[3];
    for (int a = 0; a < 3; a++) {
        e1[a] = (double)v[1][a] - (double)v[0][a];
        e2[a] = (double)v[2][a] - (double)v[0][a];
        w[a] = (double)v[0][a] - (double)ray->org[a];
    }
    n[0] = e1[1] * e2[2] - e1[2] * e2[1];
    n[1] = e1[2] * e2[0] - e1[0] * e2[2];
    n[2] = e1[0] * e2[1] - e1[1] * e2[0];
    double dn = 0, wn = 0, dd = 0, nn = 0;
    for (int a = 0; a < 3; a++) {
        dn += (double)ray->dir[a] * n[a];
        wn += w[a] * n[a];
        dd += (double)ray->dir[a] * ray->dir[a];
        nn += n[a] * n[a];
    }
    *cosine = fabs(dn) / sqrt(dd * nn);
    return wn / dn;
}

/* Regression: t used to come from the sheared edge functions (T / det of Woop et al.), which on
 * the large, obliquely seen triangles of interiors lost up to 2.6e-3 relative (sponza, sibenik;
 * found against Embree by bench_embree_secondary). Rays from points inside sibenik's box, and
 * bounces leaving the hit surfaces (short t next to large triangles, the worst case), must have
 * t within 1e-5 relative of the double-precision plane distance of the triangle hit. */
static void test_t_accuracy_on_interior(void **state)
{
    (void)state;
    kdrt_scene *s = load_shared("sibenik/sibenik.obj");
    if (!s) skip();
    kdrt_tree *tree = NULL;
    assert_int_equal(kdrt_tree_build(s, NULL, &tree), KDRT_OK);
    rng r = {0x5eed1234u};
    size_t checked = 0, bad = 0;
    double worst = 0;
    for (int i = 0; i < 40000; i++) {
        kdrt_ray ray;
        for (int a = 0; a < 3; a++) {
            float lo = tree->bounds_min[a], hi = tree->bounds_max[a];
            ray.org[a] = rng_range(&r, lo + 0.25f * (hi - lo), hi - 0.25f * (hi - lo));
            ray.dir[a] = rng_range(&r, -1.0f, 1.0f);
        }
        ray.tnear = 0.0f;
        ray.tfar = INFINITY;
        for (int bounce = 0; bounce < 2; bounce++) {
            kdrt_hit hit;
            assert_int_equal(kdrt_tree_intersect(tree, &ray, &hit), KDRT_OK);
            if (hit.prim == KDRT_INVALID_ID) break;
            double cosine, tr = ref_plane_t(s, hit.prim, &ray, &cosine);
            if (cosine > 0.05) {
                double rel = fabs((double)hit.t - tr) / fabs(tr);
                if (rel > worst) worst = rel;
                if (rel > 1e-5) {
                    if (bad < 5)
                        fprintf(stderr, "t error %.3g: org %a %a %a dir %a %a %a prim %u t %.9g, double %.9g\n",
                                rel, ray.org[0], ray.org[1], ray.org[2], ray.dir[0], ray.dir[1], ray.dir[2],
                                hit.prim, hit.t, tr);
                    bad++;
                }
                checked++;
            }
            /* leave the surface by 2^-18 of the coordinates' magnitude (the renderer's offset)
             * in a new random direction */
            float mag = 0;
            for (int a = 0; a < 3; a++) {
                ray.org[a] += hit.t * ray.dir[a];
                if (fabsf(ray.org[a]) > mag) mag = fabsf(ray.org[a]);
                ray.dir[a] = rng_range(&r, -1.0f, 1.0f);
            }
            /* offset to the side the new direction points to */
            const float *v[3];
            tri_vertices(s, hit.prim, v);
            float e1[3], e2[3], n[3];
            for (int a = 0; a < 3; a++) {
                e1[a] = v[1][a] - v[0][a];
                e2[a] = v[2][a] - v[0][a];
            }
            n[0] = e1[1] * e2[2] - e1[2] * e2[1];
            n[1] = e1[2] * e2[0] - e1[0] * e2[2];
            n[2] = e1[0] * e2[1] - e1[1] * e2[0];
            float nl = sqrtf(n[0] * n[0] + n[1] * n[1] + n[2] * n[2]), side = 0;
            if (!(nl > 0)) break;
            for (int a = 0; a < 3; a++) side += n[a] * ray.dir[a];
            for (int a = 0; a < 3; a++) ray.org[a] += (side >= 0 ? 1.0f : -1.0f) * ldexpf(mag, -18) * n[a] / nl;
        }
    }
    print_message("sibenik: %zu non-grazing hits checked, worst relative t error %.3g, %zu above 1e-5\n",
                  checked, worst, bad);
    assert_true(checked > 40000);
    assert_int_equal(bad, 0);
    kdrt_tree_release(tree);
    kdrt_scene_release(s);
}

/* The median tree (independent of the SAH builder) on a real mesh. */
static void test_median_tree_on_bunny(void **state)
{
    (void)state;
    kdrt_scene *s = load_shared("stanford-bunny.obj");
    if (!s) skip();
    test_tree tt = test_tree_new(s, 1);
    size_t hits = 0;
    assert_int_equal(check_against_brute_force(tt.tree, s, 3000, 4242, &hits), 0);
    assert_true(hits > 750);
    test_tree_free(&tt);
    kdrt_scene_release(s);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_single_leaf_and_median_trees),
        cmocka_unit_test(test_split_plane_rays),
        cmocka_unit_test(test_stack_overflow_fallback),
        cmocka_unit_test(test_degenerate_rays),
        cmocka_unit_test(test_arguments_and_empty_tree),
        cmocka_unit_test(test_batches),
        cmocka_unit_test(test_watertight_generated),
        cmocka_unit_test(test_watertight_closed_meshes),
        cmocka_unit_test(test_median_tree_on_bunny),
        cmocka_unit_test(test_t_accuracy_on_interior),
        cmocka_unit_test(test_shared_meshes_against_brute_force),
        cmocka_unit_test(test_packets),
    };
    if (getenv("KDRT_TEST_MESH")) cmocka_set_test_filter("test_shared_meshes_against_brute_force");
    return cmocka_run_group_tests(tests, NULL, NULL);
}
