/* test_build.c - the SAH kD-tree builder: argument checks, degenerate input, structure and
 * statistics of the built arrays, determinism across thread counts, progress and cancellation,
 * and tree quality on the shared meshes against a spatial-median tree and a single leaf.
 *
 * Every built tree goes through check_tree(), which walks the arrays alone: child indices in
 * range and every node reached exactly once, split planes inside their voxel, leaf lists that
 * tile the reference array in depth-first order, every usable triangle in some leaf, every
 * referenced triangle overlapping its leaf's voxel, and statistics recomputed independently. */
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
#include "scene/scene.h"
#include "testutil.h"

/* ------------------------------------------------------------------------------------------ */
/* Scenes                                                                                      */
/* ------------------------------------------------------------------------------------------ */

typedef struct rng { uint64_t s; } rng;
static uint32_t rng_u32(rng *r)
{
    r->s = r->s * 6364136223846793005ull + 1442695040888963407ull;
    return (uint32_t)(r->s >> 33);
}
static float rng_float(rng *r) { return (float)(rng_u32(r) >> 7) * (1.0f / 16777216.0f); }

/* A scene from a flat list of triangles (9 floats each). */
static kdrt_scene *scene_from(const float *tri_verts, uint32_t tri_count)
{
    kdrt_scene *s = NULL;
    assert_int_equal(kdrt_scene_create(&s), KDRT_OK);
    if (tri_count == 0) return s;
    uint32_t *idx = malloc(3 * (size_t)tri_count * sizeof *idx);
    assert_non_null(idx);
    for (uint32_t i = 0; i < 3 * tri_count; i++) idx[i] = i;
    assert_int_equal(kdrt_scene_add_mesh(s, tri_verts, 3 * tri_count, idx, tri_count, NULL, NULL,
                                         KDRT_INVALID_ID, NULL),
                     KDRT_OK);
    free(idx);
    return s;
}

/* n small random triangles in the unit cube, some big ones, a few axis-aligned. */
static kdrt_scene *random_scene(uint32_t n, uint64_t seed)
{
    rng r = {seed};
    float *v = malloc(9 * (size_t)n * sizeof *v);
    assert_non_null(v);
    for (uint32_t i = 0; i < n; i++) {
        float c[3], size = (i % 97 == 0) ? 0.3f : 0.02f;
        for (int a = 0; a < 3; a++) c[a] = rng_float(&r);
        for (int k = 0; k < 3; k++)
            for (int a = 0; a < 3; a++) v[9 * i + 3 * k + a] = c[a] + size * (rng_float(&r) - 0.5f);
        if (i % 13 == 0) /* flat in z: planar events */
            v[9 * i + 2] = v[9 * i + 5] = v[9 * i + 8] = c[2];
    }
    kdrt_scene *s = scene_from(v, n);
    free(v);
    return s;
}

static kdrt_scene *load_shared(const char *name)
{
    char buf[4096];
    const char *path = kdrt_test_scene_path(name, buf, sizeof buf);
    if (!path) return NULL;
    kdrt_scene *s = NULL;
    kdrt_status st = kdrt_scene_load(path, NULL, &s);
    if (st != KDRT_OK) fprintf(stderr, "load %s: %s\n", path, kdrt_last_error());
    assert_int_equal(st, KDRT_OK);
    return s;
}

static kdrt_tree *build(kdrt_scene *s, int32_t threads)
{
    kdrt_build_options o;
    kdrt_build_options_init(&o);
    o.threads = threads;
    kdrt_tree *t = NULL;
    kdrt_status st = kdrt_tree_build(s, &o, &t);
    if (st != KDRT_OK) fprintf(stderr, "build: %s\n", kdrt_last_error());
    assert_int_equal(st, KDRT_OK);
    assert_non_null(t);
    return t;
}

/* ------------------------------------------------------------------------------------------ */
/* Structural checks                                                                           */
/* ------------------------------------------------------------------------------------------ */

static double area(const double lo[3], const double hi[3])
{
    const double dx = hi[0] - lo[0], dy = hi[1] - lo[1], dz = hi[2] - lo[2];
    return 2.0 * (dx * dy + dy * dz + dz * dx);
}

static bool zero_area(const float *a, const float *b, const float *c)
{
    double e1[3], e2[3];
    for (int k = 0; k < 3; k++) {
        e1[k] = (double)b[k] - a[k];
        e2[k] = (double)c[k] - a[k];
    }
    return e1[1] * e2[2] - e1[2] * e2[1] == 0.0 && e1[2] * e2[0] - e1[0] * e2[2] == 0.0 &&
           e1[0] * e2[1] - e1[1] * e2[0] == 0.0;
}

/* Does the triangle overlap the closed box, within a tolerance of eps? Sutherland-Hodgman in
 * double against the box grown by eps (written independently of the builder's clipper). */
static bool tri_box_overlap(const float *v0, const float *v1, const float *v2, const double lo[3],
                            const double hi[3], double eps)
{
    double poly[2][16][3];
    int n = 3, cur = 0;
    const float *v[3] = {v0, v1, v2};
    for (int i = 0; i < 3; i++)
        for (int k = 0; k < 3; k++) poly[0][i][k] = v[i][k];
    for (int face = 0; face < 6 && n > 0; face++) {
        const int a = face / 2;
        const double bound = face % 2 ? hi[a] + eps : lo[a] - eps;
        int m = 0;
        for (int i = 0; i < n; i++) {
            const double *p = poly[cur][i], *q = poly[cur][(i + 1) % n];
            const bool pin = face % 2 ? p[a] <= bound : p[a] >= bound;
            const bool qin = face % 2 ? q[a] <= bound : q[a] >= bound;
            if (pin) memcpy(poly[cur ^ 1][m++], p, sizeof poly[0][0]);
            if (pin != qin) {
                const double u = (bound - p[a]) / (q[a] - p[a]);
                for (int k = 0; k < 3; k++) poly[cur ^ 1][m][k] = p[k] + u * (q[k] - p[k]);
                m++;
            }
        }
        n = m;
        cur ^= 1;
    }
    return n > 0;
}

typedef struct check_result {
    uint64_t nodes, leaves, empty, refs;
    uint32_t max_depth;
    double sah;
} check_result;

typedef struct walker {
    const kdrt_tree *t;
    const kdrt_scene *s;
    uint8_t *seen_node;
    uint32_t *tri_hits;
    uint64_t next_ref;
    check_result r;
    double root_area, eps;
} walker;

static void walk(walker *w, uint32_t index, double lo[3], double hi[3], uint32_t depth)
{
    const kdrt_tree *t = w->t;
    assert_true(index < t->node_count);
    assert_int_equal(w->seen_node[index], 0); /* a tree: every node reached once */
    w->seen_node[index] = 1;
    assert_true(depth <= 64);
    const kdrt__node *n = &t->nodes[index];
    const double rel = w->root_area > 0 ? area(lo, hi) / w->root_area : 1.0;
    w->r.nodes++;
    if (kdrt__node_is_leaf(n)) {
        const uint32_t first = kdrt__node_index(n), count = n->word.prim_count;
        w->r.leaves++;
        w->r.empty += count == 0;
        if (depth > w->r.max_depth) w->r.max_depth = depth;
        w->r.sah += (double)t->options.cost_intersect * count * rel;
        /* leaves tile the reference array in depth-first order */
        if (count) assert_int_equal(first, w->next_ref);
        w->next_ref += count;
        assert_true(w->next_ref <= t->leaf_ref_count);
        for (uint32_t i = 0; i < count; i++) {
            const uint32_t tri = kdrt__leaf_ids(t, n)[i];
            assert_true(tri < w->s->triangle_count);
            w->tri_hits[tri]++;
            const float *v[3];
            for (int k = 0; k < 3; k++) v[k] = &w->s->positions[3 * (size_t)w->s->tri_vertex[3 * (size_t)tri + k]];
            if (!tri_box_overlap(v[0], v[1], v[2], lo, hi, w->eps)) {
                fprintf(stderr, "triangle %u does not overlap its leaf %u [%g %g %g]-[%g %g %g]\n", tri,
                        index, lo[0], lo[1], lo[2], hi[0], hi[1], hi[2]);
                fail();
            }
        }
        return;
    }
    const uint32_t axis = kdrt__node_axis(n), child = kdrt__node_index(n);
    const double split = n->word.split;
    assert_true(split >= lo[axis] && split <= hi[axis]); /* never outside the voxel */
    assert_true(child + 1 < t->node_count);
    assert_true(child > index); /* children after their parent */
    w->r.sah += (double)t->options.cost_traversal * rel;
    double lhi[3], rlo[3];
    memcpy(lhi, hi, sizeof lhi);
    memcpy(rlo, lo, sizeof rlo);
    lhi[axis] = split;
    rlo[axis] = split;
    walk(w, child, lo, lhi, depth + 1);
    walk(w, child + 1, rlo, hi, depth + 1);
}

/* Checks every invariant listed at the top; returns the independently recomputed figures. */
static check_result check_tree(const kdrt_tree *t)
{
    const kdrt_scene *s = kdrt_tree_scene(t);
    assert_non_null(s);
    assert_true(t->node_count >= 1);
    walker w;
    memset(&w, 0, sizeof w);
    w.t = t;
    w.s = s;
    w.seen_node = calloc(t->node_count, 1);
    w.tri_hits = calloc(s->triangle_count + 1, sizeof *w.tri_hits);
    assert_non_null(w.seen_node);
    assert_non_null(w.tri_hits);
    double lo[3], hi[3], ext = 0;
    for (int a = 0; a < 3; a++) {
        lo[a] = t->bounds_min[a];
        hi[a] = t->bounds_max[a];
    }
    bool empty_bounds = !(lo[0] <= hi[0]);
    if (!empty_bounds) {
        for (int a = 0; a < 3; a++) ext = fmax(ext, fmax(fabs(lo[a]), fabs(hi[a])));
        w.root_area = area(lo, hi);
        w.eps = 1e-5 * ext + 1e-30;
    }
    walk(&w, 0, lo, hi, 0);
    assert_int_equal(w.r.nodes, t->node_count);
    assert_int_equal(w.next_ref, t->leaf_ref_count);
    assert_int_equal(w.r.leaves, (t->node_count + 1) / 2);
    for (size_t i = 0; i < s->triangle_count; i++) {
        const float *v[3];
        for (int k = 0; k < 3; k++) v[k] = &s->positions[3 * (size_t)s->tri_vertex[3 * i + k]];
        if (zero_area(v[0], v[1], v[2])) {
            assert_int_equal(w.tri_hits[i], 0); /* dropped, as documented */
        } else if (w.tri_hits[i] == 0) {
            fprintf(stderr, "triangle %zu is in no leaf\n", i);
            fail();
        }
        /* the root box holds every usable triangle */
        if (!zero_area(v[0], v[1], v[2]))
            for (int k = 0; k < 3; k++)
                for (int a = 0; a < 3; a++) assert_true(v[k][a] >= lo[a] && v[k][a] <= hi[a]);
    }
    /* the statistics agree with the walk */
    kdrt_tree_stats st;
    assert_int_equal(kdrt_tree_get_stats(t, &st), KDRT_OK);
    assert_int_equal(st.node_count, w.r.nodes);
    assert_int_equal(st.leaf_count, w.r.leaves);
    assert_int_equal(st.empty_leaf_count, w.r.empty);
    assert_int_equal(st.triangle_refs, t->leaf_ref_count);
    assert_int_equal(st.max_depth, w.r.max_depth);
    assert_true(st.max_depth <= t->options.max_depth);
    assert_true(fabs(st.sah_cost - w.r.sah) <= 1e-9 * fmax(1.0, w.r.sah));
    /* a built tree holds its nodes and leaf rows only (lib/kdtree/leafrows.c) */
    assert_null(t->tris);
    assert_null(t->leaf_refs);
    assert_int_equal(st.bytes, (uint64_t)t->node_count * 8 + (uint64_t)t->leaf_ref_count * 40);
    assert_true(st.build_seconds >= 0.0);
    free(w.seen_node);
    free(w.tri_hits);
    return w.r;
}

/* ------------------------------------------------------------------------------------------ */
/* Options and arguments                                                                       */
/* ------------------------------------------------------------------------------------------ */

static void test_options(void **state)
{
    (void)state;
    kdrt_build_options o;
    memset(&o, 0xab, sizeof o);
    kdrt_build_options_init(&o);
    assert_true(o.cost_traversal > 0 && o.cost_intersect > 0);
    assert_true(o.empty_bonus >= 0 && o.empty_bonus < 1);
    assert_int_equal(o.max_depth, 0);
    assert_int_equal(o.threads, 0);
    assert_null(o.progress);
    assert_null(o.progress_user);
    kdrt_build_options_init(NULL); /* ignored */
}

static void test_bad_arguments(void **state)
{
    (void)state;
    kdrt_scene *s = random_scene(50, 1);
    kdrt_tree *t = (kdrt_tree *)&t; /* must be reset to NULL on failure */
    assert_int_equal(kdrt_tree_build(NULL, NULL, &t), KDRT_ERR_INVALID_ARGUMENT);
    assert_null(t);
    assert_int_equal(kdrt_tree_build(s, NULL, NULL), KDRT_ERR_INVALID_ARGUMENT);
    kdrt_build_options o;
    struct { int field; float value; } bad[] = {
        {0, NAN}, {0, -1.0f}, {0, 0.0f}, {0, INFINITY}, {1, NAN}, {1, -2.0f},
        {2, 1.0f}, {2, -0.1f}, {2, NAN}, {2, 1.5f},
    };
    for (size_t i = 0; i < sizeof bad / sizeof bad[0]; i++) {
        kdrt_build_options_init(&o);
        float *f = bad[i].field == 0 ? &o.cost_traversal : bad[i].field == 1 ? &o.cost_intersect : &o.empty_bonus;
        *f = bad[i].value;
        t = (kdrt_tree *)&t;
        assert_int_equal(kdrt_tree_build(s, &o, &t), KDRT_ERR_INVALID_ARGUMENT);
        assert_null(t);
        assert_true(strlen(kdrt_last_error()) > 0);
    }
    kdrt_build_options_init(&o);
    o.max_depth = 65;
    assert_int_equal(kdrt_tree_build(s, &o, &t), KDRT_ERR_INVALID_ARGUMENT);
    kdrt_build_options_init(&o);
    o.threads = -1;
    assert_int_equal(kdrt_tree_build(s, &o, &t), KDRT_ERR_INVALID_ARGUMENT);
    /* a failed build leaves the scene editable */
    const float tri[9] = {0, 0, 0, 1, 0, 0, 0, 1, 0};
    const uint32_t idx[3] = {0, 1, 2};
    assert_int_equal(kdrt_scene_add_mesh(s, tri, 3, idx, 1, NULL, NULL, KDRT_INVALID_ID, NULL), KDRT_OK);
    /* max_depth 64 is allowed; the build freezes the scene and retains it */
    kdrt_build_options_init(&o);
    o.max_depth = 64;
    assert_int_equal(kdrt_tree_build(s, &o, &t), KDRT_OK);
    assert_ptr_equal(kdrt_tree_scene(t), s);
    assert_int_equal(kdrt_scene_add_mesh(s, tri, 3, idx, 1, NULL, NULL, KDRT_INVALID_ID, NULL),
                     KDRT_ERR_INVALID_STATE);
    kdrt_scene_release(s); /* the tree keeps it alive */
    check_tree(t);
    kdrt_tree_retain(t);
    kdrt_tree_release(t);
    assert_non_null(kdrt_tree_scene(t)->positions);
    kdrt_tree_release(t);
    kdrt_tree_release(NULL);
    kdrt_tree_retain(NULL);
    assert_null(kdrt_tree_scene(NULL));
    kdrt_tree_stats st;
    assert_int_equal(kdrt_tree_get_stats(NULL, &st), KDRT_ERR_INVALID_ARGUMENT);
}

/* ------------------------------------------------------------------------------------------ */
/* Degenerate input                                                                            */
/* ------------------------------------------------------------------------------------------ */

static void test_empty_scene(void **state)
{
    (void)state;
    kdrt_scene *s = scene_from(NULL, 0);
    kdrt_tree *t = build(s, 0);
    assert_int_equal(t->node_count, 1);
    assert_true(kdrt__node_is_leaf(&t->nodes[0]));
    assert_int_equal(t->nodes[0].word.prim_count, 0);
    assert_int_equal(t->leaf_ref_count, 0);
    kdrt_tree_stats st;
    assert_int_equal(kdrt_tree_get_stats(t, &st), KDRT_OK);
    assert_int_equal(st.node_count, 1);
    assert_int_equal(st.leaf_count, 1);
    assert_int_equal(st.empty_leaf_count, 1);
    assert_int_equal(st.triangle_refs, 0);
    assert_true(st.sah_cost == 0.0);
    assert_true(t->bounds_min[0] > t->bounds_max[0]); /* empty box */
    kdrt_tree_release(t);
    kdrt_scene_release(s);
}

static void test_single_triangle(void **state)
{
    (void)state;
    const float tri[9] = {0, 0, 0, 1, 0, 0, 0, 1, 0.5f};
    kdrt_scene *s = scene_from(tri, 1);
    kdrt_tree *t = build(s, 1);
    check_tree(t);
    assert_true(t->leaf_ref_count >= 1);
    for (int a = 0; a < 3; a++) {
        assert_true(t->bounds_min[a] == fminf(tri[a], fminf(tri[3 + a], tri[6 + a])));
        assert_true(t->bounds_max[a] == fmaxf(tri[a], fmaxf(tri[3 + a], tri[6 + a])));
    }
    kdrt_tree_release(t);
    kdrt_scene_release(s);
}

static void test_zero_area(void **state)
{
    (void)state;
    /* good triangles interleaved with points, lines, and collinear triangles */
    enum { N = 60 };
    float v[9 * N];
    rng r = {7};
    for (int i = 0; i < N; i++) {
        float *p = &v[9 * i];
        for (int k = 0; k < 9; k++) p[k] = rng_float(&r);
        if (i % 3 == 1) { /* collinear, with exact binary fractions: c - a = 2 (b - a) */
            const float a0[3] = {(float)i / 64, 0.25f, 0.5f}, d[3] = {0.125f, 0.0625f, -0.25f};
            for (int a = 0; a < 3; a++) {
                p[a] = a0[a];
                p[3 + a] = a0[a] + d[a];
                p[6 + a] = a0[a] + 2 * d[a];
            }
        } else if (i % 3 == 2) { /* a point */
            for (int a = 0; a < 3; a++) p[3 + a] = p[6 + a] = p[a];
        }
    }
    kdrt_scene *s = scene_from(v, N);
    kdrt_tree *t = build(s, 2);
    check_tree(t); /* good ones present, degenerate ones absent */
    kdrt_tree_release(t);
    kdrt_scene_release(s);
    /* only degenerate triangles: a tree with one empty leaf */
    const float pts[18] = {1, 1, 1, 1, 1, 1, 1, 1, 1, 0, 0, 0, 1, 1, 1, 2, 2, 2};
    s = scene_from(pts, 2);
    t = build(s, 1);
    assert_int_equal(t->node_count, 1);
    assert_int_equal(t->leaf_ref_count, 0);
    check_tree(t);
    kdrt_tree_release(t);
    kdrt_scene_release(s);
}

/* Axis-aligned quads on the planes z = 0, 1, ..., 7 and x = 0.5, 1.5: many triangles lie in
 * candidate split planes, and the splits at those planes must put them on one side. */
static void test_split_planes(void **state)
{
    (void)state;
    enum { GRID = 6, N = 8 * GRID * GRID * 2 + 2 * GRID * GRID * 2 };
    float *v = malloc(9 * (size_t)N * sizeof *v), *p = v;
    assert_non_null(v);
    for (int plane = 0; plane < 10; plane++) {
        for (int i = 0; i < GRID; i++) {
            for (int j = 0; j < GRID; j++) {
                float q[4][3];
                for (int c = 0; c < 4; c++) {
                    const float u = (float)(i + (c == 1 || c == 2)), w = (float)(j + (c >= 2));
                    if (plane < 8) {
                        q[c][0] = u; q[c][1] = w; q[c][2] = (float)plane;
                    } else {
                        q[c][0] = plane == 8 ? 0.5f : 1.5f; q[c][1] = u; q[c][2] = w;
                    }
                }
                const int order[6] = {0, 1, 2, 0, 2, 3};
                for (int k = 0; k < 6; k++, p += 3) memcpy(p, q[order[k]], sizeof q[0]);
            }
        }
    }
    kdrt_scene *s = scene_from(v, N);
    free(v);
    for (int threads = 1; threads <= 2; threads++) {
        kdrt_tree *t = build(s, threads);
        check_tree(t);
        /* some split lies exactly in one of the planes */
        int in_plane = 0;
        for (uint32_t i = 0; i < t->node_count; i++) {
            const kdrt__node *n = &t->nodes[i];
            if (!kdrt__node_is_leaf(n) && kdrt__node_axis(n) == 2 && n->word.split == floorf(n->word.split))
                in_plane++;
        }
        assert_true(in_plane > 0);
        kdrt_tree_release(t);
    }
    kdrt_scene_release(s);
}

/* All triangles in z = 0.25: the root box is flat; no split may be on z, surface areas of flat
 * boxes are those of their two faces. */
static void test_one_plane(void **state)
{
    (void)state;
    enum { GRID = 24, N = GRID * GRID * 2 };
    float *v = malloc(9 * (size_t)N * sizeof *v), *p = v;
    assert_non_null(v);
    for (int i = 0; i < GRID; i++) {
        for (int j = 0; j < GRID; j++) {
            const float x0 = (float)i, y0 = (float)j;
            const float quad[6][3] = {{x0, y0, 0.25f}, {x0 + 1, y0, 0.25f}, {x0 + 1, y0 + 1, 0.25f},
                                      {x0, y0, 0.25f}, {x0 + 1, y0 + 1, 0.25f}, {x0, y0 + 1, 0.25f}};
            memcpy(p, quad, sizeof quad);
            p += 18;
        }
    }
    kdrt_scene *s = scene_from(v, N);
    free(v);
    kdrt_tree *t = build(s, 2);
    check_result r = check_tree(t);
    assert_true(t->bounds_min[2] == 0.25f && t->bounds_max[2] == 0.25f);
    assert_true(r.leaves > 16); /* it did subdivide */
    for (uint32_t i = 0; i < t->node_count; i++)
        if (!kdrt__node_is_leaf(&t->nodes[i])) assert_true(kdrt__node_axis(&t->nodes[i]) != 2);
    kdrt_tree_stats st;
    kdrt_tree_get_stats(t, &st);
    assert_true(isfinite(st.sah_cost) && st.sah_cost > 0);
    assert_true(st.sah_cost < t->options.cost_intersect * N / 10);
    kdrt_tree_release(t);
    kdrt_scene_release(s);
}

/* 2000 copies of one triangle (plus a few others): the build must stop (no split helps). */
static void test_identical_triangles(void **state)
{
    (void)state;
    enum { N = 2000 };
    float *v = malloc(9 * (size_t)N * sizeof *v);
    assert_non_null(v);
    const float tri[9] = {0.1f, 0.2f, 0.3f, 0.9f, 0.25f, 0.35f, 0.4f, 0.8f, 0.7f};
    for (int i = 0; i < N; i++) memcpy(&v[9 * i], tri, sizeof tri);
    for (int i = 0; i < 5; i++) v[9 * i] += 5.0f + (float)i; /* stragglers far away */
    kdrt_scene *s = scene_from(v, N);
    free(v);
    kdrt_tree *t = build(s, 2);
    check_result r = check_tree(t);
    kdrt_tree_stats st;
    kdrt_tree_get_stats(t, &st);
    assert_true(st.max_depth <= t->options.max_depth);
    assert_true(r.nodes < 2000); /* no runaway subdivision */
    kdrt_tree_release(t);
    kdrt_scene_release(s);
}

static void test_random_scene_structure(void **state)
{
    (void)state;
    kdrt_scene *s = random_scene(3000, 42);
    kdrt_tree *t = build(s, 0);
    check_tree(t);
    kdrt_tree_stats st;
    kdrt_tree_get_stats(t, &st);
    assert_true(st.triangle_refs >= 3000);
    assert_true(st.average_leaf_triangles > 0);
    assert_true(st.average_leaf_depth > 0 && st.average_leaf_depth <= st.max_depth);
    /* far cheaper than one leaf of all 3000: 38.9 against 750 at C_I = 0.25 (the traversal
     * steps, which do not scale with C_I, are most of it) */
    assert_true(st.sah_cost < 0.06 * t->options.cost_intersect * 3000);
    kdrt_tree_release(t);
    kdrt_scene_release(s);
}

/* Options change the tree as documented: a depth cap, and a minimum leaf size. */
static void test_depth_and_leaf_size(void **state)
{
    (void)state;
    kdrt_scene *s = random_scene(2000, 3);
    kdrt_build_options o;
    kdrt_build_options_init(&o);
    o.max_depth = 5;
    kdrt_tree *t = NULL;
    assert_int_equal(kdrt_tree_build(s, &o, &t), KDRT_OK);
    check_tree(t);
    kdrt_tree_stats st;
    kdrt_tree_get_stats(t, &st);
    assert_true(st.max_depth <= 5);
    kdrt_tree_release(t);

    kdrt_build_options_init(&o);
    o.min_leaf_size = 64;
    assert_int_equal(kdrt_tree_build(s, &o, &t), KDRT_OK);
    check_tree(t);
    /* every inner node had more than 64 triangles: its leaves below hold at least... just check
     * that the tree is much smaller than the default one */
    kdrt_tree_stats st64;
    kdrt_tree_get_stats(t, &st64);
    kdrt_tree_release(t);
    t = build(s, 1);
    kdrt_tree_get_stats(t, &st);
    assert_true(st64.node_count * 4 < st.node_count);
    kdrt_tree_release(t);
    kdrt_scene_release(s);
}

/* ------------------------------------------------------------------------------------------ */
/* Determinism                                                                                 */
/* ------------------------------------------------------------------------------------------ */

static void same_tree(const kdrt_tree *a, const kdrt_tree *b)
{
    assert_int_equal(a->node_count, b->node_count);
    assert_int_equal(a->leaf_ref_count, b->leaf_ref_count);
    assert_memory_equal(a->nodes, b->nodes, (size_t)a->node_count * sizeof *a->nodes);
    assert_memory_equal(a->leaf_rows, b->leaf_rows, (size_t)a->leaf_ref_count * KDRT__ROW_FLOATS * sizeof(float));
    assert_memory_equal(a->bounds_min, b->bounds_min, sizeof a->bounds_min);
    assert_memory_equal(a->bounds_max, b->bounds_max, sizeof a->bounds_max);
    assert_true(a->stats.sah_cost == b->stats.sah_cost);
}

static void check_determinism(kdrt_scene *s)
{
    kdrt_tree *t1 = build(s, 1);
    check_tree(t1);
    for (int threads = 2; threads <= 4; threads *= 2) {
        kdrt_tree *tn = build(s, threads);
        same_tree(t1, tn);
        kdrt_tree_release(tn);
    }
    kdrt_tree_release(t1);
}

static void test_determinism_random(void **state)
{
    (void)state;
    kdrt_scene *s = random_scene(30000, 99); /* large enough for the task levels */
    check_determinism(s);
    kdrt_scene_release(s);
}

static void test_determinism_bunny(void **state)
{
    (void)state;
    kdrt_scene *s = load_shared("stanford-bunny.obj");
    if (!s) skip();
    check_determinism(s);
    kdrt_scene_release(s);
}

/* ------------------------------------------------------------------------------------------ */
/* Progress and cancellation                                                                   */
/* ------------------------------------------------------------------------------------------ */

typedef struct progress_log {
    int calls, inside, overlap, out_of_range;
    double last, first, max_backstep;
    double cancel_at; /* return 1 once fraction >= cancel_at */
    int cancelled_calls;
} progress_log;

static int on_progress(void *user, double f)
{
    progress_log *p = user;
    if (__atomic_add_fetch(&p->inside, 1, __ATOMIC_ACQ_REL) != 1) p->overlap = 1;
    if (!(f >= 0.0 && f <= 1.0)) p->out_of_range = 1; /* no cmocka assert off the main thread */
    if (p->calls == 0) p->first = f;
    else if (p->last - f > p->max_backstep) p->max_backstep = p->last - f;
    p->last = f;
    p->calls++;
    int stop = f >= p->cancel_at;
    p->cancelled_calls += stop;
    __atomic_sub_fetch(&p->inside, 1, __ATOMIC_ACQ_REL);
    return stop;
}

static void test_progress(void **state)
{
    (void)state;
    kdrt_scene *s = random_scene(30000, 5);
    kdrt_build_options o;
    kdrt_build_options_init(&o);
    progress_log log;
    memset(&log, 0, sizeof log);
    log.cancel_at = 2.0; /* never */
    o.progress = on_progress;
    o.progress_user = &log;
    o.threads = 2;
    kdrt_tree *t = NULL;
    assert_int_equal(kdrt_tree_build(s, &o, &t), KDRT_OK);
    assert_int_equal(log.overlap, 0);
    assert_int_equal(log.out_of_range, 0);
    assert_true(log.calls >= 3);
    assert_true(log.first == 0.0);
    assert_true(log.last == 1.0);
    assert_true(log.max_backstep == 0.0); /* monotonic */
    assert_null(t->options.progress);
    /* the callback does not change the tree */
    kdrt_tree *plain = build(s, 1);
    same_tree(t, plain);
    kdrt_tree_release(plain);
    kdrt_tree_release(t);
    kdrt_scene_release(s);
}

static void test_cancel(void **state)
{
    (void)state;
    kdrt_scene *s = random_scene(30000, 6);
    const double at[] = {0.0, 0.3, 0.9};
    for (int threads = 1; threads <= 2; threads++) {
        for (size_t i = 0; i < sizeof at / sizeof at[0]; i++) {
            kdrt_build_options o;
            kdrt_build_options_init(&o);
            progress_log log;
            memset(&log, 0, sizeof log);
            log.cancel_at = at[i];
            o.progress = on_progress;
            o.progress_user = &log;
            o.threads = threads;
            kdrt_tree *t = (kdrt_tree *)&t;
            assert_int_equal(kdrt_tree_build(s, &o, &t), KDRT_ERR_CANCELLED);
            assert_null(t);
            assert_int_equal(log.overlap, 0);
            assert_int_equal(log.cancelled_calls, 1); /* no call after the one that cancelled */
            assert_int_equal(log.out_of_range, 0);
            assert_true(log.last >= at[i]);
        }
    }
    /* a cancelled build does not freeze the scene */
    const float tri[9] = {0, 0, 0, 1, 0, 0, 0, 1, 0};
    const uint32_t idx[3] = {0, 1, 2};
    assert_int_equal(kdrt_scene_add_mesh(s, tri, 3, idx, 1, NULL, NULL, KDRT_INVALID_ID, NULL), KDRT_OK);
    kdrt_scene_release(s);
}

/* ------------------------------------------------------------------------------------------ */
/* Quality on the shared meshes                                                                */
/* ------------------------------------------------------------------------------------------ */

/* SAH cost of a naive tree: spatial median of the longest axis, triangles by bounding-box
 * overlap (no clipping), leaves at <= 4 triangles or depth 20. Same cost constants. */
static double median_cost(const kdrt_scene *s, const uint32_t *tris, size_t n, const double lo[3],
                          const double hi[3], int depth, double root_area, const kdrt_build_options *o,
                          float (*bb)[6])
{
    const double rel = area(lo, hi) / root_area;
    if (n <= 4 || depth >= 20) return o->cost_intersect * (double)n * rel;
    int axis = 0;
    for (int a = 1; a < 3; a++)
        if (hi[a] - lo[a] > hi[axis] - lo[axis]) axis = a;
    const double mid = 0.5 * (lo[axis] + hi[axis]);
    uint32_t *l = malloc(n * sizeof *l), *r = malloc(n * sizeof *r);
    assert_non_null(l);
    assert_non_null(r);
    size_t nl = 0, nr = 0;
    for (size_t i = 0; i < n; i++) {
        if (bb[tris[i]][axis] <= mid) l[nl++] = tris[i];
        if (bb[tris[i]][3 + axis] >= mid) r[nr++] = tris[i];
    }
    double lhi[3], rlo[3];
    memcpy(lhi, hi, sizeof lhi);
    memcpy(rlo, lo, sizeof rlo);
    lhi[axis] = rlo[axis] = mid;
    const double cost = o->cost_traversal * rel + median_cost(s, l, nl, lo, lhi, depth + 1, root_area, o, bb) +
                        median_cost(s, r, nr, rlo, hi, depth + 1, root_area, o, bb);
    free(l);
    free(r);
    return cost;
}

static void check_quality(const char *name)
{
    kdrt_scene *s = load_shared(name);
    if (!s) skip();
    kdrt_tree *t = build(s, 0);
    check_tree(t);
    kdrt_tree_stats st;
    kdrt_tree_get_stats(t, &st);
    const size_t n = s->triangle_count;
    float(*bb)[6] = malloc(n * sizeof *bb);
    uint32_t *all = malloc(n * sizeof *all);
    assert_non_null(bb);
    assert_non_null(all);
    for (size_t i = 0; i < n; i++) {
        all[i] = (uint32_t)i;
        for (int a = 0; a < 3; a++) {
            bb[i][a] = INFINITY;
            bb[i][3 + a] = -INFINITY;
        }
        for (int k = 0; k < 3; k++) {
            const float *v = &s->positions[3 * (size_t)s->tri_vertex[3 * i + k]];
            for (int a = 0; a < 3; a++) {
                bb[i][a] = fminf(bb[i][a], v[a]);
                bb[i][3 + a] = fmaxf(bb[i][3 + a], v[a]);
            }
        }
    }
    double lo[3], hi[3];
    for (int a = 0; a < 3; a++) {
        lo[a] = t->bounds_min[a];
        hi[a] = t->bounds_max[a];
    }
    const double leaf = t->options.cost_intersect * (double)n;
    const double median = median_cost(s, all, n, lo, hi, 0, area(lo, hi), &t->options, bb);
    fprintf(stderr, "%s: SAH cost %.2f, spatial median %.2f, single leaf %.0f; %llu nodes, %llu refs, "
            "%.3f s\n", name, st.sah_cost, median, leaf, (unsigned long long)st.node_count,
            (unsigned long long)st.triangle_refs, st.build_seconds);
    assert_true(st.sah_cost < 0.75 * median);
    assert_true(st.sah_cost < 0.01 * leaf);
    free(bb);
    free(all);
    kdrt_tree_release(t);
    kdrt_scene_release(s);
}

static void test_quality_bunny(void **state)
{
    (void)state;
    check_quality("stanford-bunny.obj");
}

static void test_quality_dragon(void **state)
{
    (void)state;
    check_quality("dragon.obj");
}

static void test_quality_sibenik(void **state)
{
    (void)state;
    check_quality("sibenik/sibenik.obj"); /* axis-aligned walls, zero-area triangles */
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_options),
        cmocka_unit_test(test_bad_arguments),
        cmocka_unit_test(test_empty_scene),
        cmocka_unit_test(test_single_triangle),
        cmocka_unit_test(test_zero_area),
        cmocka_unit_test(test_split_planes),
        cmocka_unit_test(test_one_plane),
        cmocka_unit_test(test_identical_triangles),
        cmocka_unit_test(test_random_scene_structure),
        cmocka_unit_test(test_depth_and_leaf_size),
        cmocka_unit_test(test_determinism_random),
        cmocka_unit_test(test_determinism_bunny),
        cmocka_unit_test(test_progress),
        cmocka_unit_test(test_cancel),
        cmocka_unit_test(test_quality_bunny),
        cmocka_unit_test(test_quality_dragon),
        cmocka_unit_test(test_quality_sibenik),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
