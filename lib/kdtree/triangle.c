/* triangle.c - precomputation of the 48-byte triangle records (see triangle.h).
 *
 * Choice of the default test (KDRT__TRI_DEFAULT = watertight), measured with
 *     bench_rays --runs 5 --leaks 30000 dragon.obj armadillo.obj stanford-bunny.obj
 *     bench_rays --runs 5 --leaks 0 --view inside sibenik/sibenik.obj sponza-dabrovic.obj.gz
 * (SAH tree of kdrt_build_options_init, 512x512 primary rays, 1 thread, Mrays per CPU-second,
 * shared and heavily loaded 2-core machine; leaks: rays aimed exactly at vertices and edges of
 * the closed meshes, see tests/bench/bench_rays.c):
 *
 *                      closest hit           any hit            leaks
 *                      watertight  Wald      watertight  Wald   watertight  Wald
 *     dragon 100k      3.33        3.42      2.61        2.87   0           1321 (4.4%)
 *     armadillo 100k   3.17        3.25      2.12        2.28   0           2067 (6.9%)
 *     bunny 69k        4.14        3.99      3.26        3.50   (open mesh: 6 and 1785)
 *     sibenik (inside) 4.96        5.42      3.61        4.33   -
 *     sponza (inside)  4.75        4.99      5.34        6.19   -
 *
 * The projection test is within noise on the scanned meshes (-4% to +3% closest hit) and 5-10%
 * faster on the interiors (large triangles, where its early t test rejects cheaply), but it leaks
 * 4-7% of rays aimed at shared vertices and edges; the watertight test leaks none (also none in
 * tests/unit/test_traverse.c on dragon, armadillo, a quantized icosphere and a cube). Neither
 * wins on both counts, and a leak is a visible hole, so the watertight test is the default (and,
 * since the leaf rows of leafrows.c hold its records, the only test of the tree's own queries).
 *
 * t of the watertight test: the paper's T/det (scaled barycentric combination of the sheared z)
 * was off by up to 2.6e-3 relative on the large triangles of interiors seen from close by
 * (bench_embree_secondary --dump on sponza: 154 of 158 disagreeing primary rays had Embree right;
 * sibenik: 61 of 67k hits in test_traverse beyond 1e-5). It is now the plane distance in double,
 * clamped to the triangle's extent along the ray (triangle.h): worst 1.6e-7 relative on the
 * same sibenik rays, 0 Embree-right disagreements on sponza, at +3% instructions on dragon
 * closest hit before the rest of that change's tuning. */
#include "kdtree/triangle.h"

#include <string.h>

void kdrt__tri_make_watertight(kdrt__tri *tri, const float a[3], const float b[3], const float c[3])
{
    /* The vertices bit for bit: watertightness rests on neighbours reading the same values. */
    memset(tri, 0, sizeof *tri);
    memcpy(&tri->data[0], a, 3 * sizeof(float));
    memcpy(&tri->data[3], b, 3 * sizeof(float));
    memcpy(&tri->data[6], c, 3 * sizeof(float));
}

void kdrt__tri_make_wald(kdrt__tri *tri, const float a[3], const float b[3], const float c[3])
{
    static const int next[5] = {1, 2, 0, 1, 2};
    memset(tri, 0, sizeof *tri);
    /* edges and normal in double so that the record is as accurate as float storage allows */
    double e1[3], e2[3], n[3];
    for (int i = 0; i < 3; i++) {
        e1[i] = (double)b[i] - (double)a[i];
        e2[i] = (double)c[i] - (double)a[i];
    }
    n[0] = e1[1] * e2[2] - e1[2] * e2[1];
    n[1] = e1[2] * e2[0] - e1[0] * e2[2];
    n[2] = e1[0] * e2[1] - e1[1] * e2[0];
    int k = fabs(n[0]) >= fabs(n[1]) ? (fabs(n[0]) >= fabs(n[2]) ? 0 : 2)
                                     : (fabs(n[1]) >= fabs(n[2]) ? 1 : 2);
    int ku = next[k], kv = next[k + 1];
    /* barycentrics in the (u, v) projection: h - a = beta e1 + gamma e2 */
    double det = e1[ku] * e2[kv] - e1[kv] * e2[ku];
    uint32_t kbits = 3u; /* degenerate: never hit */
    if (n[k] != 0.0 && det != 0.0 && isfinite(det)) {
        kbits = (uint32_t)k;
        tri->data[0] = (float)(n[ku] / n[k]);
        tri->data[1] = (float)(n[kv] / n[k]);
        tri->data[2] = (float)((n[0] * a[0] + n[1] * a[1] + n[2] * a[2]) / n[k]);
        double b_nu = e2[kv] / det, b_nv = -e2[ku] / det;
        double c_nu = -e1[kv] / det, c_nv = e1[ku] / det;
        tri->data[4] = (float)b_nu;
        tri->data[5] = (float)b_nv;
        tri->data[6] = (float)(-(b_nu * a[ku] + b_nv * a[kv]));
        tri->data[8] = (float)c_nu;
        tri->data[9] = (float)c_nv;
        tri->data[10] = (float)(-(c_nu * a[ku] + c_nv * a[kv]));
    }
    memcpy(&tri->data[3], &kbits, sizeof kbits);
}

kdrt_status kdrt__tris_build_as(const kdrt_scene *scene, kdrt__tri_test test, kdrt__tri **out)
{
    *out = NULL;
    size_t n = scene->triangle_count;
    if (n > SIZE_MAX / sizeof(kdrt__tri))
        return kdrt__fail(KDRT_ERR_LIMIT, "too many triangles for the triangle records (%zu)", n);
    kdrt__tri *tris = kdrt__aligned_alloc(n * sizeof(kdrt__tri));
    if (!tris) return kdrt__fail(KDRT_ERR_OUT_OF_MEMORY, "triangle records: %zu bytes", n * sizeof(kdrt__tri));
    const float *pos = scene->positions;
    for (size_t i = 0; i < n; i++) {
        const uint32_t *vi = &scene->tri_vertex[3 * i];
        const float *a = &pos[3 * (size_t)vi[0]], *b = &pos[3 * (size_t)vi[1]], *c = &pos[3 * (size_t)vi[2]];
        if (test == KDRT__TRI_WALD)
            kdrt__tri_make_wald(&tris[i], a, b, c);
        else
            kdrt__tri_make_watertight(&tris[i], a, b, c);
    }
    *out = tris;
    return KDRT_OK;
}

kdrt_status kdrt__tris_build(const kdrt_scene *scene, kdrt__tri **out)
{
    return kdrt__tris_build_as(scene, KDRT__TRI_DEFAULT, out);
}
